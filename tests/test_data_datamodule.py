"""Dataset sources on fake files, the LightningDataModule and the Hydra configs."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from m4depthu.data.base import DatasetRootError
from m4depthu.data.csv_split import SplitError
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.data.decode import MIDAIR_MAX_DEPTH, DecodeError
from m4depthu.data.kitti import KittiSource
from m4depthu.data.midair_splits import generate_training_splits
from m4depthu.data.registry import UnknownDatasetKind, get_source, import_source_module
from m4depthu.data.tartanair import TartanAirSource
from tests.data.recordings import SAMPLE_OPTIONS
from tests.fake_datasets import write_fake_kitti, write_fake_midair, write_fake_tartanair
from tests.helpers import CONF, compose_config


@pytest.fixture(scope="module")
def midair(tmp_path_factory):
    root = write_fake_midair(tmp_path_factory.mktemp("midair"), size=32, trajectories=6, rows=17)
    generate_training_splits(root, root / "splits")
    return root


def _module(root, **kwargs):
    args = dict(
        kind="midair",
        root=root,
        train_split=root / "splits/train_data",
        val_split=root / "splits/train_data",
        val_trajectories=["traj_0004"],
        test_split=root / "splits/test_data",
        image_size=(16, 16),
        batch_size=2,
        seed=0,
    )
    args.update(kwargs)
    return M4DepthDataModule(**args)


def test_midair_fit_batches(midair):
    dm = _module(midair)
    dm.setup("fit")
    assert len(dm.train_dataset) == 3 * 2  # train: index 1, 2, 5 (0, 3 are test, 4 validation) × floor(17 / 8)
    batch = next(iter(dm.train_dataloader()))
    assert batch["image"].shape == (2, 4, 3, 16, 16) and batch["depth"].shape == (2, 4, 1, 16, 16)
    torch.testing.assert_close(batch["focal"], torch.full((2, 2), 8.0))
    assert batch["new_traj"].tolist() == [[True, False, False, False]] * 2
    for key in ("image", "depth", "rotation", "translation"):
        assert torch.isfinite(batch[key]).all(), key
    # zero disparity rows (sky) are far but finite, nowhere NaN
    assert float(batch["depth"].max()) <= MIDAIR_MAX_DEPTH and float(batch["depth"].max()) > 500
    val = list(dm.val_dataloader())  # the held-out flight, streamed whole
    assert len(val) == 17 and val[0]["image"].shape == (1, 1, 3, 16, 16)
    assert [bool(b["new_traj"]) for b in val] == [True] + [False] * 16
    assert all(b["sample_id"][0].split(":")[0].endswith("traj_0004.csv") for b in val)


def test_midair_test_stream_and_motion(midair):
    dm = _module(midair)
    dm.setup("test")
    items = list(dm.test_dataloader())
    assert len(items) == 2 * 17 and items[0]["image"].shape == (1, 1, 3, 16, 16)
    assert items[0]["new_traj"].tolist() == [[True]] and not items[1]["new_traj"].any()
    assert items[3]["sample_id"][0].endswith("traj_0000.csv:3")
    assert items[17]["new_traj"].tolist() == [[True]] and items[17]["sample_id"][0].endswith("traj_0003.csv:0")
    # constant yaw rate 0.1 rad/s, speed 2 m/s, 0.16 s per row: rotation about the camera y axis
    angle = 0.1 * 0.16
    torch.testing.assert_close(
        items[5]["rotation"][0, 0],
        torch.tensor([np.cos(angle / 2), 0, np.sin(angle / 2), 0], dtype=torch.float32),
        atol=2e-6,
        rtol=0,
    )
    assert float(items[5]["translation"][0, 0, 2]) == pytest.approx(20 * np.sin(angle), abs=2e-6)


def test_augmentation_is_seeded_and_depends_on_epoch(midair):
    a, b = _module(midair, seed=3), _module(midair, seed=3)
    a.setup("fit"), b.setup("fit")
    for dm in (a, b):
        dm.train_dataset.set_epoch(2)
    torch.testing.assert_close(a.train_dataset[1]["image"], b.train_dataset[1]["image"])
    b.train_dataset.set_epoch(5)
    images = [b.train_dataset[i]["image"] for i in range(len(b.train_dataset))]
    assert any(not torch.equal(x, a.train_dataset[i]["image"]) for i, x in enumerate(images))


def test_missing_root_says_how_to_get_it(tmp_path):
    dm = _module(tmp_path / "nothing", train_split="midair/train_data")
    with pytest.raises(DatasetRootError, match=r"nothing.*midair\.ulg\.ac\.be"):
        dm.setup("fit")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DatasetRootError, match=r"first image.*000004\.JPEG.*midair\.ulg\.ac\.be"):
        _module(tmp_path / "empty", test_split="midair/test_data").setup("test")
    with pytest.raises(DatasetRootError, match="cvlibs"):
        KittiSource(tmp_path / "nokitti", "kitti-raw-filtered/test_data")
    with pytest.raises(DatasetRootError, match="tartanair"):
        TartanAirSource(tmp_path / "notartan", "tartanair")


def test_missing_and_corrupt_frame_files_are_named(midair, tmp_path):
    root = write_fake_midair(tmp_path / "m", size=16, trajectories=2, rows=9)
    generate_training_splits(root, root / "splits")
    jpeg = root / "Kite_training/sunny/color_left/trajectory_0000/000008.JPEG"
    jpeg.write_bytes(b"not a jpeg at all")
    dm = _module(root, augment=False)
    dm.setup("test")
    with pytest.raises(DecodeError, match=r"trajectory_0000/000008\.JPEG"):
        dm.test_dataset[1]
    (root / "Kite_training/sunny/stereo_disparity/trajectory_0000/000012.PNG").unlink()
    with pytest.raises(FileNotFoundError, match=r"trajectory_0000/000012\.PNG"):
        dm.test_dataset[2]


def test_kitti_source(tmp_path):
    root, split = write_fake_kitti(tmp_path, size=(30, 90), sequences=2)
    source = KittiSource(root, split, size=(20, 60))
    assert source.depth_is_sparse and source.kind == "kitti"
    focal, principal = source.camera(0, 1)
    np.testing.assert_allclose(focal, [0.58 * 60, 1.92 * 20], rtol=1e-6)
    np.testing.assert_allclose(principal, [0.49 * 60, 0.46 * 20], rtol=1e-6)
    _, depth = source.load_frame(0, 3)
    raw = cv2.imread(str(root / source.trajectories[0].table["depth"].iloc[3]), cv2.IMREAD_UNCHANGED) / 256.0
    rows = np.floor((np.arange(20) + 0.5) * 30 / 20).astype(int)
    cols = np.floor((np.arange(60) + 0.5) * 90 / 60).astype(int)
    np.testing.assert_allclose(depth, raw[rows][:, cols], rtol=1e-6)  # nearest, 0 stays 0
    _, cropped = source.load_frame(0, 3, evaluation=True)
    assert cropped[: int(0.40810811 * 20)].max() == 0 and np.array_equal(cropped[10:19, 3:57], depth[10:19, 3:57])
    # all four rows of a sequence share the depth of the last frame
    assert source.trajectories[0].table["depth"].iloc[:4].nunique() == 1


def test_tartanair_source(tmp_path):
    root, split = write_fake_tartanair(tmp_path, frames=2)
    source = TartanAirSource(root, split)
    image, depth = source.load_frame(0, 1)
    assert image.shape == (384, 512, 3) and depth.shape == (384, 512)
    focal, principal = source.camera(0, 0)
    np.testing.assert_allclose(np.concatenate([focal, principal]), [256, 256, 256, 192])
    assert (depth[:, :30] == 0).all() and (depth[:, 40:] > 0).all()  # black columns masked
    assert not source.new_traj(0, 1) and source.new_traj(0, 0)
    assert TartanAirSource(root, split, size=(240, 320)).camera(0, 0)[0].tolist() == [160.0, 160.0]


#: What a data option needs from the user (its ``???`` keys), per option: a recording's root and intrinsics.
REQUIRED = {"tum_rgbd": SAMPLE_OPTIONS}


def _compose(name, overrides=()):
    """conf/data/<name>.yaml as train.py composes it (paths resolved), the ``data`` node."""
    return compose_config("train", [f"data={name}", *REQUIRED.get(name, ()), *overrides]).data


DATA_CONFIGS = sorted(p.stem for p in (CONF / "data").glob("*.yaml"))
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))
# The input sizes of the paper's datasets (and the synthetic default): a regression check on their
# configs. A config of a dataset added later is not listed here: it is checked against its own YAML
# and its registered source's default_size, so adding a dataset does not touch this test.
PAPER_SIZES = {
    "midair": (384, 384),
    "kitti": (256, 768),
    "synthetic": (64, 64),
    "tartanair": (384, 512),
    "kitti_rmvd": (384, 1280),
}


def expected_size_and_kind(name: str, cfg) -> tuple[tuple[int, int], str]:
    """The (H, W) and kind a data config must give its data module."""
    family = name if name in PAPER_SIZES else name.split("_")[0]
    if family in PAPER_SIZES:
        return PAPER_SIZES[family], ("midair" if family == "synthetic" else family)
    import_source_module(cfg.get("source_module"))
    get_source(cfg.kind)  # a registered kind
    return (None if cfg.image_size is None else tuple(cfg.image_size)), cfg.kind


@pytest.mark.parametrize("name", DATA_CONFIGS)
def test_hydra_configs_instantiate(name):
    cfg = _compose(name)
    dm = instantiate(cfg)
    assert isinstance(dm, M4DepthDataModule)
    assert (dm.image_size, dm.kind) == expected_size_and_kind(name, cfg)


def test_a_dataset_added_later_is_checked_without_editing_this_test(tmp_path):
    """A config of a dataset outside PAPER_SIZES (the registered test dataset, its image_size left to
    the base config: None, its source's default_size) is checked against its own YAML."""
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "fake_lidar.yaml").write_text(
        "defaults:\n  - _base/dataset@_here_\n  - _self_\n\nkind: fake_lidar\nsource_module: tests.fake_lidar_dataset\n"
        f"root: {tmp_path}\n"
    )
    cfg = compose_config("train", [f"hydra.searchpath=[file://{tmp_path}]", "data=fake_lidar"]).data
    assert expected_size_and_kind("fake_lidar", cfg) == (None, "fake_lidar")
    dm = instantiate(cfg)
    assert (dm.image_size, dm.kind) == (None, "fake_lidar")
    with pytest.raises(UnknownDatasetKind, match="no_such_kind"):
        expected_size_and_kind("no_such_kind", OmegaConf.merge(cfg, {"kind": "no_such_kind"}))


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_composes_and_builds_its_module(name, tmp_path):
    from m4depthu.model.checkpoint import save_network
    from m4depthu.model.network import M4DepthU
    from m4depthu.training.run import build_module

    required = []
    if name == "finetune":  # a recording and the checkpoint to start from
        save_network(M4DepthU(levels=2), tmp_path / "start.ckpt")
        required = [*SAMPLE_OPTIONS, f"model.init_weights={tmp_path / 'start.ckpt'}"]
    cfg = compose_config("train", [f"experiment={name}", "model.net.levels=2", *required])
    assert isinstance(instantiate(cfg.data), M4DepthDataModule)
    module = build_module(cfg)
    assert module.net.uncertainty_mode == module.loss.uncertainty_mode == cfg.loss.uncertainty_mode
    assert cfg.task_name == name


@pytest.mark.slow
def test_derived_data_configs_differ_from_their_base_only_where_they_say():
    from omegaconf import OmegaConf

    def plain(name):
        return OmegaConf.to_container(_compose(name), resolve=True)

    midair = plain("midair")
    for climate in [n for n in DATA_CONFIGS if n.startswith("midair_")]:
        derived = plain(climate)
        changed = {k for k in midair if midair[k] != derived[k]}
        assert changed == {"train_split", "val_split", "val_trajectories", "test_split", "split_hint"}, climate
        assert derived["test_split"].endswith(climate.replace("_", "-"))
    winter = plain("tartanair_winter")
    for scene in [n for n in DATA_CONFIGS if n.startswith("tartanair_") and n != "tartanair_winter"]:
        assert {k for k in winter if winter[k] != plain(scene)[k]} == {"test_split"}, scene


def test_robustness_config_says_how_to_generate(tmp_path, monkeypatch):
    monkeypatch.setenv("M4DEPTHU_MIDAIR_EVAL_SPLITS", str(tmp_path / "eval"))
    monkeypatch.setenv("M4DEPTHU_MIDAIR_ROOT", str(tmp_path))
    dm = instantiate(_compose("midair_foggy"))
    with pytest.raises(SplitError, match=r"midair-foggy.*python -m m4depthu\.data\.midair_splits --eval"):
        dm.setup("test")


def test_paths_come_from_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("M4DEPTHU_MIDAIR_ROOT", str(tmp_path / "mid"))
    monkeypatch.setenv("M4DEPTHU_CACHE_DIR", str(tmp_path / "cache"))
    assert Path(instantiate(_compose("midair")).root) == tmp_path / "mid"
    assert Path(instantiate(_compose("synthetic")).root) == tmp_path / "cache" / "synthetic"


@pytest.mark.slow
@pytest.mark.manual
def test_synthetic_config_default_path(tmp_path, monkeypatch):
    """The shipped synthetic config end to end (generation at 128², a few minutes on 2 cores)."""
    pytest.importorskip("m4depthu.data.synthetic")
    monkeypatch.setenv("M4DEPTHU_CACHE_DIR", str(tmp_path))
    dm = instantiate(_compose("synthetic", ["num_workers=0"]))
    dm.prepare_data()
    dm.setup("fit")
    batch = next(iter(dm.train_dataloader()))
    assert batch["image"].shape == (3, 4, 3, 64, 64) and torch.isfinite(batch["depth"]).all()
    assert (tmp_path / "synthetic" / "splits" / "train_data").is_dir()


def test_frame_cache_gives_the_same_batches_and_keeps_to_its_budget(midair):
    plain = _module(midair)
    cached = _module(midair, frame_cache_mb=1)
    plain.setup("fit")
    cached.setup("fit")
    source = cached.train_dataset.source
    assert source.frame_cache_bytes == 2**20 and plain.train_dataset.source.frame_cache_bytes == 0
    decodes = []
    decode = source.load_frame
    source.load_frame = lambda *a, **k: decodes.append(a) or decode(*a, **k)
    per_epoch = []
    for epoch in range(2):  # the second epoch is read from memory, with other windows and augmentations
        for a, b in zip(plain.train_dataloader(), cached.train_dataloader()):
            assert a["sample_id"] == b["sample_id"]
            for key in ("image", "depth", "rotation", "translation", "focal", "principal", "new_traj"):
                assert torch.equal(a[key], b[key]), (epoch, key)
        per_epoch.append(len(decodes))
    # all frames fit in 1 MiB: each is decoded once, however often the two epochs' windows read it
    assert per_epoch[0] > 0 and len(set(decodes)) == len(decodes)
    image, depth = source.frame(*decodes[0])
    assert source.frame(*decodes[0])[0] is image  # from memory
    assert not image.flags.writeable and not depth.flags.writeable  # a caller cannot alter the cache
    with pytest.raises(ValueError, match="read-only"):
        depth[0, 0] = 1.0
    # a budget of one 16x16 frame (colour + depth, float32): the first frame is kept, no other
    one = _module(midair, frame_cache_mb=(16 * 16 * 4 * 4) / 2**20)
    one.setup("fit")
    small = one.train_dataset.source
    first = small.frame(0, 0)
    assert small.frame(0, 0)[0] is first[0] and small.frame(0, 1)[0] is not small.frame(0, 1)[0]
    with pytest.raises(ValueError, match="frame_cache_mb must be >= 0"):
        _module(midair, frame_cache_mb=-1)
