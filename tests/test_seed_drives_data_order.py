"""One ``seed``: the run's top-level seed is the data module's (data order, window offsets,
augmentation draws), as ``-m seed=1,2,3`` composes each job; the synthetic set's generator seed
(``data.synthetic.seed``) stays one fixed data set."""

from __future__ import annotations

import pytest
import torch
from hydra.utils import instantiate

from m4depthu.data.midair_splits import generate_training_splits
from tests.fake_datasets import write_fake_midair
from tests.helpers import compose_config


@pytest.fixture(scope="module")
def fake_midair(tmp_path_factory):
    root = write_fake_midair(tmp_path_factory.mktemp("midair"), size=16, trajectories=6, rows=17)
    generate_training_splits(root, root / "splits")
    return root


def test_seed_is_the_data_seed_and_the_generator_seed_stays():
    cfg = compose_config("train", ["seed=5"])
    assert cfg.seed == 5 and cfg.data.seed == 5
    assert cfg.data.synthetic.seed == 0  # the synthetic set's generator seed: the same data set for every run
    assert compose_config("train").data.seed == 42  # the default run: as before
    assert compose_config("eval", ["ckpt_path=x"]).data.seed == 42  # eval.py has no seed of its own


def _training_data(seed: int, root):
    """The data module ``python train.py seed=<seed>`` builds, on the fake Mid-Air set: its first
    epoch's window order, each window's rows, and whether each window is flipped."""
    cfg = compose_config("train", [f"seed={seed}"])
    common = dict(
        root=str(root),
        train_split=str(root / "splits/train_data"),
        val_split=None,
        val_trajectories=None,
        test_split=None,
        synthetic=None,
        image_size=[16, 16],
        batch_size=2,
        num_workers=0,
        frame_cache_mb=0,
    )
    flipped = instantiate(
        cfg.data, **common, augment=True, augmentations={"horizontal_flip": True, "color": False}
    )  # merged into data/synthetic.yaml's
    plain = instantiate(cfg.data, **common, augment=False)
    for dm in (flipped, plain):
        dm.setup("fit")
    assert flipped.seed == seed
    order = [index for _, index in flipped.train_dataloader().sampler]
    rows = [flipped.train_dataset.window_rows(i) for i in range(len(flipped.train_dataset))]
    flips = [
        torch.equal(flipped.train_dataset[i]["image"], plain.train_dataset[i]["image"].flip(-1))
        for i in range(len(flipped.train_dataset))
    ]
    first_batch = next(iter(flipped.train_dataloader()))["image"]
    return order, rows, flips, first_batch


@pytest.mark.slow
def test_three_seeds_give_three_data_orders_and_one_seed_the_same(fake_midair):
    runs = {seed: _training_data(seed, fake_midair) for seed in (1, 2, 3)}
    assert len(runs[1][0]) == 8  # 4 training flights x 2 chunks of 8 rows
    for a, b in ((1, 2), (1, 3), (2, 3)):
        order_a, rows_a, flips_a, batch_a = runs[a]
        order_b, rows_b, flips_b, batch_b = runs[b]
        assert order_a != order_b, (a, b)  # the shuffle
        assert rows_a != rows_b, (a, b)  # the window offsets
        assert flips_a != flips_b, (a, b)  # the augmentation draws
        assert not torch.equal(batch_a, batch_b), (a, b)
    order, rows, flips, batch = _training_data(2, fake_midair)
    assert (order, rows, flips) == runs[2][:3] and torch.equal(batch, runs[2][3])
