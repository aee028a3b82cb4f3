"""docs/data.md "Adding a dataset", followed for a dataset outside the package: the sparse-depth
source of tests/fake_lidar_dataset.py (registered as ``fake_lidar`` by its decorator), a data
config of its own in a folder of its own that starts from ``_base/dataset`` and names the module
in ``source_module``, used by the data module, the evaluation protocol, the training module and
eval.py's rules. Its kind does not contain "kitti": the sparse rules come from the source."""

from __future__ import annotations

import sys
from functools import partial
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra.utils import instantiate

from m4depthu.data import registry
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.evaluation.models import evaluation_rules
from m4depthu.evaluation.protocol import EvaluationProtocol
from tests.fake_lidar_dataset import SEQUENCE_LENGTH, write_fake_lidar
from tests.helpers import compose_config, tiny_net

DRIVES, SEQUENCES = 2, 3


@pytest.fixture
def fake_lidar(tmp_path: Path) -> dict[str, Path]:
    """The dataset on disk and a config folder holding data/fake_lidar.yaml (step 3 of the checklist)."""
    root, split = write_fake_lidar(tmp_path / "fake_lidar", drives=DRIVES, sequences=SEQUENCES)
    conf = tmp_path / "my_conf"
    (conf / "data").mkdir(parents=True)
    (conf / "data" / "fake_lidar.yaml").write_text(
        "defaults:\n  - _base/dataset@_here_\n  - _self_\n\n"
        "kind: fake_lidar\nsource_module: tests.fake_lidar_dataset\n"
        f"root: {root}\ntest_split: {split}\nnum_workers: 0\n"
    )
    return {"root": root, "split": split, "conf": conf}


def compose_fake(fake_lidar: dict[str, Path], *overrides: str, name: str = "eval"):
    extra = ["ckpt_path=unused"] if name == "eval" else []
    return compose_config(
        name, [f"hydra.searchpath=[file://{fake_lidar['conf']}]", "data=fake_lidar", *extra, *overrides]
    )


def test_the_config_names_only_what_differs_from_the_base(fake_lidar):
    data = compose_fake(fake_lidar).data
    assert data._target_ == "m4depthu.data.datamodule.M4DepthDataModule"
    assert (data.kind, data.seq_len, data.batch_size, data.train_split, data.image_size) == (
        "fake_lidar",
        4,
        3,
        None,
        None,
    )


def test_the_data_config_imports_the_module_that_registers_the_source(fake_lidar, monkeypatch):
    """Nothing in m4depthu names the module: the datamodule imports ``source_module`` first."""
    monkeypatch.delitem(registry._SOURCES, "fake_lidar")
    monkeypatch.delitem(sys.modules, "tests.fake_lidar_dataset")
    with pytest.raises(
        registry.UnknownDatasetKind, match=r"'fake_lidar'.*kitti, kitti_rmvd, midair, tartanair.*source_module"
    ):
        registry.get_source("fake_lidar")
    datamodule = instantiate(compose_fake(fake_lidar).data)
    assert datamodule.source_class is registry.get_source("fake_lidar")
    assert datamodule.source_class.__module__ == "tests.fake_lidar_dataset" and datamodule.depth_is_sparse


def test_a_source_module_that_does_not_import_is_named(fake_lidar):
    from m4depthu.evaluation.models import EvaluationError

    with pytest.raises(
        registry.SourceModuleError, match=r"data.source_module='tests.no_such_module' cannot be imported"
    ):
        M4DepthDataModule(kind="fake_lidar", source_module="tests.no_such_module")
    with pytest.raises(EvaluationError, match=r"data.source_module='tests.no_such_module'"):  # eval.py: one line
        evaluation_rules(compose_fake(fake_lidar, "data.source_module=tests.no_such_module"))


def stream(datamodule: M4DepthDataModule, protocols: list[EvaluationProtocol]) -> list[np.ndarray]:
    """Feed the test stream (estimate = 1.1 x ground truth, random uncertainty) to every protocol;
    returns the ground truth of every frame in stream order."""
    generator = torch.Generator().manual_seed(0)
    frames = []
    for batch in datamodule.test_dataloader():
        gt = batch["depth"][:, 0]
        estimate = torch.where(gt > 0, 1.1 * gt, torch.full_like(gt, 5.0))
        uncertainty = torch.rand(gt.shape, generator=generator)
        for protocol in protocols:
            protocol.update(estimate, uncertainty, gt, batch["new_traj"][:, 0])
        frames.append(gt[0, 0].numpy())
    return frames


def test_the_protocol_applies_the_sparse_rules_the_source_declares(fake_lidar):
    datamodule = instantiate(compose_fake(fake_lidar).data)
    datamodule.setup("test")
    source = datamodule.test_dataset.source
    assert type(source).__name__ == "FakeLidarSource" and "kitti" not in source.kind
    by_source = EvaluationProtocol.for_source(datamodule.kind)
    by_name = EvaluationProtocol.from_dataset_name(datamodule.kind)  # the reference's name rule
    assert by_source.kitti_like and by_source.kitti_stride == SEQUENCE_LENGTH and not by_name.kitti_like
    frames = stream(datamodule, [by_source, by_name])
    assert len(frames) == DRIVES * SEQUENCES * SEQUENCE_LENGTH

    sparse, dense = by_source.compute(), by_name.compute()
    # The source's rules: the last row of each sequence only, every one of its points in the AuSE
    # (full resolution, no every-4th-frame subset).
    scored = frames[SEQUENCE_LENGTH - 1 :: SEQUENCE_LENGTH]
    assert int(sparse["num_images"]) == DRIVES * SEQUENCES
    assert int(sparse["AuSE_num_pixels"]) == sum(int(((g > 1e-3) & (g < 80.0)).sum()) for g in scored)
    assert float(sparse["AbsRel"]) == pytest.approx(0.1, abs=1e-5)
    # What the name rule would have done: the dense rules (every row but the first of a sequence,
    # the AuSE on a subset at half resolution), scoring rows whose depth is not their own.
    assert int(dense["num_images"]) == DRIVES * SEQUENCES * (SEQUENCE_LENGTH - 1)
    assert int(dense["AuSE_num_pixels"]) < int(sparse["AuSE_num_pixels"])


def test_training_and_eval_take_the_rules_from_the_source(fake_lidar):
    from m4depthu.losses import RelativeParallaxLoss
    from m4depthu.training.module import M4DepthULitModule

    instantiate(compose_fake(fake_lidar).data)  # imports the source module, as train.py does first
    module = M4DepthULitModule(
        tiny_net(),
        RelativeParallaxLoss(),
        partial(torch.optim.SGD, lr=1e-3),
        val_dataset_name="midair",
        test_dataset_name="fake_lidar",
    )
    assert module.test_protocol.kitti_like and module.test_protocol.kitti_stride == SEQUENCE_LENGTH
    assert not module.val_protocol.kitti_like

    rules = evaluation_rules(compose_fake(fake_lidar))
    assert rules.sparse and rules.scored_frame_stride == SEQUENCE_LENGTH and rules.max_depth == 80.0
    # dataset_name overrides the source's rules: a registered kind gives its source's rules.
    assert not evaluation_rules(compose_fake(fake_lidar, "dataset_name=midair")).sparse
