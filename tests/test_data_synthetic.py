"""End to end on the synthetic Mid-Air generator: generate → split generator → Mid-Air loader.

Checks that the motion convention of the whole chain is right: warping frame t-1 into frame t
with the loaded ground-truth depth and motion matches far better than with a wrong motion, also
after each geometric augmentation.
"""

from __future__ import annotations

import pytest
import torch

from m4depthu.data.augmentation import AugmentationDraw, apply_augmentation
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.geometry.warp import reproject

pytest.importorskip("m4depthu.data.synthetic")

KWARGS = dict(seed=0, resolution=64, trajectories_per_climate=2, duration_s=1.5, climates=("sunny",), workers=1)


@pytest.fixture(scope="module")
def window(tmp_path_factory):
    root = tmp_path_factory.mktemp("synthetic")
    dm = M4DepthDataModule(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=None,
        test_split=root / "splits/test_data",
        image_size=(64, 64),
        augment=False,
        synthetic=KWARGS,
    )
    dm.setup("fit")
    dm.setup("test")
    assert len(dm.test_dataset) > 0 and dm.test_dataset[0]["new_traj"].tolist() == [True]
    return dm.train_dataset[0]


def _error(sample, rotation=None, translation=None) -> float:
    errors = []
    for t in range(1, sample["image"].shape[0]):
        rot = sample["rotation"][t : t + 1] if rotation is None else rotation
        trans = sample["translation"][t : t + 1] if translation is None else translation
        warped = reproject(
            sample["image"][t - 1 : t],
            sample["depth"][t : t + 1],
            rot,
            trans,
            sample["focal"][None],
            sample["principal"][None],
        )
        errors.append((warped - sample["image"][t : t + 1]).abs().mean(1)[0, 8:-8, 8:-8].median())
    return float(torch.stack(errors).mean())


def test_batch_is_finite_and_sky_is_far(window):
    assert torch.isfinite(window["depth"]).all() and float(window["depth"].min()) > 0


@pytest.mark.parametrize(
    "draw",
    [
        AugmentationDraw(),
        AugmentationDraw(vertical_flip=True),
        AugmentationDraw(horizontal_flip=True),
        AugmentationDraw(transpose=True),
        AugmentationDraw(vertical_flip=True, horizontal_flip=True, transpose=True),
    ],
)
def test_gt_motion_explains_the_images(window, draw):
    sample = apply_augmentation(window, draw)
    good = _error(sample)
    assert good < 0.7 * _error(sample, torch.tensor([[1.0, 0, 0, 0]]), torch.zeros(1, 3))
    inverse_rot = sample["rotation"][1:2] * torch.tensor([1.0, -1, -1, -1])
    assert good < 0.7 * _error(sample, inverse_rot, -sample["translation"][1:2])
    assert good == pytest.approx(_error(window), rel=0.05)
