"""Model selection never sees the test set: train, validation and test splits share no flight."""

from __future__ import annotations

from pathlib import Path

import pytest
from hydra.utils import instantiate
from omegaconf import open_dict

from m4depthu.data.csv_split import SplitError, trajectory_name
from m4depthu.data.datamodule import M4DepthDataModule, check_disjoint_splits
from m4depthu.data.midair_splits import generate_training_splits
from m4depthu.data.windows import StreamingDataset
from tests.data.recordings import SAMPLE_OPTIONS
from tests.fake_datasets import write_fake_midair
from tests.helpers import CONF, REPO, compose_config

DATA_CONFIGS = sorted(p.stem for p in (CONF / "data").glob("*.yaml"))


def data_config(name: str):
    cfg = compose_config("train", [f"data={name}", *(SAMPLE_OPTIONS if name == "tum_rgbd" else [])])
    with open_dict(cfg):
        cfg.paths.output_dir = "unused"
        cfg.paths.cache_dir = str(REPO / "data_cache")
    return cfg


def names(files: list[Path]) -> set[str]:
    return {trajectory_name(p) for p in files}


@pytest.mark.parametrize("name", DATA_CONFIGS)
def test_every_data_config_keeps_train_val_and_test_disjoint(name):
    cfg = data_config(name)
    datamodule = instantiate(cfg.data)
    if name == "synthetic":
        pytest.importorskip("m4depthu.data.synthetic")
        datamodule.prepare_data()  # the synthetic splits exist once the set is generated
    elif cfg.data.train_split is None and cfg.data.val_split is None:
        assert cfg.data.test_split is not None  # test-only sets (robustness, TartanAir)
        return
    if not datamodule.source_class.reads_split_csvs:  # a recording cut in time: no frame in two parts
        datamodule.check()
        datasets = {"train": datamodule.train_dataset, "val": datamodule.val_dataset, "test": datamodule.test_dataset}
        frames = {k: {p for t in d.source.trajectories for p in t.table["camera_l"]} for k, d in datasets.items()}
        for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
            assert frames[a] and not (frames[a] & frames[b]), f"data={name}: {a} and {b} share frames"
        return
    files = datamodule.split_files()
    assert set(files) == {"train", "val", "test"}, f"{name}: every training set has a validation split"
    for a, b in (("train", "val"), ("train", "test"), ("val", "test")):
        shared = names(files[a]) & names(files[b])
        assert not shared, f"data={name}: {a} and {b} share {sorted(shared)[:5]}"
    # ... and no file either (frames of one flight under another name would be caught here).
    paths = {stage: {p.resolve() for p in f} for stage, f in files.items()}
    assert not (paths["train"] & paths["val"]) and not (paths["val"] & paths["test"])
    check_disjoint_splits(files)


def test_midair_validation_holds_out_whole_flights_in_every_climate():
    files = instantiate(data_config("midair").data).split_files()
    assert len(files["val"]) == 14 and names(files["val"]) == {"traj_0001", "traj_0013"}
    assert len(files["train"]) == 128 - 14 and len(files["test"]) == 64
    climates = {p.parent.name for p in files["val"]}
    assert climates == {"sunny", "cloudy", "foggy", "sunset", "fall", "spring", "winter"}


def test_kitti_validation_drives_are_left_out_of_training():
    files = instantiate(data_config("kitti").data).split_files()
    assert len(files["val"]) == 6 and len(files["train"]) == 31 - 6
    assert all(p.parent.name == "val_data" for p in files["val"])


def test_synthetic_default_has_dedicated_validation_flights():
    pytest.importorskip("m4depthu.data.synthetic")
    datamodule = instantiate(data_config("synthetic").data)
    datamodule.prepare_data()
    files = datamodule.split_files()
    assert (len(files["train"]), len(files["val"]), len(files["test"])) == (16, 4, 10)
    assert {p.stem for p in files["val"]} == {"traj_0001", "traj_0004"}
    assert {p.stem for p in files["test"]} == {f"traj_{i:04d}" for i in (0, 3, 6, 9, 12)}


@pytest.fixture(scope="module")
def fake_midair(tmp_path_factory):
    root = write_fake_midair(tmp_path_factory.mktemp("midair"), size=32, trajectories=4, rows=17)
    generate_training_splits(root, root / "splits")
    return root


def test_a_leaking_validation_split_is_refused(fake_midair):
    root = fake_midair
    dm = M4DepthDataModule(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=root / "splits/test_data",
        test_split=root / "splits/test_data",
        image_size=(16, 16),
        batch_size=1,
    )
    with pytest.raises(SplitError, match=r"val and test splits share .*traj_0000"):
        dm.setup("fit")
    dm = M4DepthDataModule(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=root / "splits/train_data",
        test_split=None,
        image_size=(16, 16),
        batch_size=1,
    )
    with pytest.raises(SplitError, match=r"train and val splits share"):
        dm.setup("fit")


def test_held_out_trajectories_are_streamed_whole_and_never_trained_on(fake_midair):
    root = fake_midair
    dm = M4DepthDataModule(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=root / "splits/train_data",
        val_trajectories=["traj_0001"],
        test_split=root / "splits/test_data",
        image_size=(16, 16),
        batch_size=1,
        db_seq_len=4,
    )
    dm.setup("fit")
    assert [trajectory_name(t.csv_path) for t in dm.train_dataset.source.trajectories] == ["traj_0002"]
    assert [trajectory_name(t.csv_path) for t in dm.val_dataset.source.trajectories] == ["traj_0001"]
    assert isinstance(dm.val_dataset, StreamingDataset)
    batches = list(dm.val_dataloader())
    rows = len(dm.val_dataset.source.trajectories[0])
    assert len(batches) == rows and all(b["image"].shape[:2] == (1, 1) for b in batches)
    assert [bool(b["new_traj"][0, 0]) for b in batches] == [True] + [False] * (rows - 1)
    # The reference's 4-frame windows stay available.
    windows = M4DepthDataModule(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=root / "splits/train_data",
        val_trajectories=["traj_0001"],
        val_seq_len=4,
        test_split=None,
        image_size=(16, 16),
        batch_size=1,
        db_seq_len=4,
    )
    windows.setup("validate")
    assert next(iter(windows.val_dataloader()))["image"].shape[:2] == (1, 4)


def test_an_unknown_held_out_name_is_named(fake_midair):
    root = fake_midair
    dm = M4DepthDataModule(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=root / "splits/train_data",
        val_trajectories=["traj_0042"],
        test_split=None,
        image_size=(16, 16),
    )
    with pytest.raises(SplitError, match="traj_0042"):
        dm.setup("fit")


def test_the_paper_command_runs_the_paper_schedule():
    """`python train.py loss=urho data=midair` is the paper's training, not the minutes-long default."""
    paper = compose_config("train", ["loss=urho", "data=midair"])
    default = compose_config("train")
    shortened = compose_config("train", ["data=midair", "trainer.max_steps=10"])
    baseline = compose_config("train", ["loss=uz", "data=midair"])
    for cfg in (paper, baseline):
        assert cfg.trainer.max_steps == 250000 and cfg.trainer.val_check_interval == 2902
        assert cfg.data.batch_size == 3 and list(cfg.data.image_size) == [384, 384] and cfg.data.seq_len == 4
        assert cfg.callbacks.model_checkpoint.monitor == "val/AuSE_AbsRel" and cfg.data.val_split is not None
        assert cfg.model.optimizer._target_.endswith("KerasAdam") and cfg.model.optimizer.lr == 1e-4
        assert cfg.test_baselines is False
    assert baseline.loss.uncertainty_mode == "probabilistic"
    assert default.trainer.max_steps < 5000 and default.data.kind == "midair" and default.test_baselines is True
    assert shortened.trainer.max_steps == 10
