"""data=tum_rgbd: the source of a user's recording, through the data module and the config."""

from __future__ import annotations

import numpy as np
import pytest
from hydra.utils import instantiate

from m4depthu.data.base import SourceOptionError
from m4depthu.data.csv_split import SplitError
from m4depthu.data.datamodule import M4DepthDataModule
from m4depthu.data.decode import DecodeError
from m4depthu.data.frame_fit import FrameFit
from m4depthu.data.tum_recording import associate_recording
from tests.data.recordings import SAMPLE, SAMPLE_INTRINSICS, SAMPLE_OPTIONS, copy_sample, write_recording
from tests.helpers import compose_config


def _module(root, **options) -> M4DepthDataModule:
    keys = dict(
        kind="tum_rgbd", root=root, train_split="train", val_split="val", test_split="test", image_size=(64, 64)
    )
    keys.update(options)
    return M4DepthDataModule(**keys)


def test_the_sample_splits_in_time_with_no_window_reaching_the_later_parts():
    dm = _module(SAMPLE, intrinsics=SAMPLE_INTRINSICS, db_seq_len=4)
    dm.setup("fit")
    dm.setup("test")
    recording = associate_recording(SAMPLE)
    stamps = {str(SAMPLE / name): recording.stamps_ns[i] for i, name in enumerate(recording.rgb)}

    def part_stamps(source):
        return [stamps[path] for t in source.trajectories for path in t.table["camera_l"]]

    train, val, test = (part_stamps(d.source) for d in (dm.train_dataset, dm.val_dataset, dm.test_dataset))
    assert (len(train), len(val), len(test)) == (34, 4, 10)  # 48 frames cut [0.7, 0.1, 0.2]: round(33.6), round(38.4)
    assert max(train) < min(val) and max(val) < min(test)
    for index in range(len(dm.train_dataset)):  # every window stays inside the training part
        trajectory, rows = dm.train_dataset.window_rows(index)
        assert trajectory == 0 and max(rows) < len(train)


def test_a_window_carries_the_recordings_motion_depth_and_fitted_intrinsics():
    dm = _module(SAMPLE, intrinsics=SAMPLE_INTRINSICS, image_size=(64, 128), db_seq_len=4, augment=False)
    dm.setup("fit")
    sample = dm.train_dataset[(0, 0)]
    assert sample["image"].shape == (4, 3, 64, 128) and sample["depth"].shape == (4, 1, 64, 128)
    focal, principal = FrameFit((120, 160), (64, 128)).intrinsics(SAMPLE_INTRINSICS)
    np.testing.assert_allclose(sample["focal"].numpy(), focal)
    np.testing.assert_allclose(sample["principal"].numpy(), principal)
    depth = sample["depth"].numpy()
    assert (depth == 0).any() and 0.5 < np.median(depth[depth > 0]) < 3.0  # holes kept as 0; metres
    recording = associate_recording(SAMPLE)
    trajectory, rows = dm.train_dataset.window_rows(0)
    relative = np.linalg.inv(recording.poses[rows[1] - 1]) @ recording.poses[rows[1]]
    np.testing.assert_allclose(sample["translation"][1].numpy(), relative[:3, 3], atol=1e-6)


def test_frame_stride_and_training_offsets_multiply_the_training_trajectories():
    dm = _module(SAMPLE, intrinsics=SAMPLE_INTRINSICS, frame_stride=3, train_offsets=3, db_seq_len=4)
    dm.setup("fit")
    lengths = [len(t) for t in dm.train_dataset.source.trajectories]
    assert len(lengths) == 3 and lengths == [12, 11, 11]  # 34 training frames, every 3rd from offsets 0, 1, 2
    assert len(dm.val_dataset.source.trajectories) == 1


def test_several_recordings_named_by_part(tmp_path):
    for name in ("a", "b", "c"):
        write_recording(tmp_path / name, frames=10)
    dm = _module(
        tmp_path, intrinsics=[40, 40, 32, 24], train_recordings=["a", "b"], val_recordings=["c"], test_split=None
    )
    dm.setup("fit")
    assert [len(t) for t in dm.train_dataset.source.trajectories] == [10, 10]
    with pytest.raises(SplitError, match="in both data.train_recordings and data.val_recordings"):
        _module(tmp_path, intrinsics=[40, 40, 32, 24], train_recordings=["a"], val_recordings=["a"]).setup("fit")
    with pytest.raises(SplitError, match="names 'z', not a recording"):
        _module(tmp_path, intrinsics=[40, 40, 32, 24], train_recordings=["z"]).setup("fit")


@pytest.mark.parametrize(
    ("options", "error", "message"),
    [
        ({"intrinsics": None}, SourceOptionError, "data.intrinsics=None"),
        ({"intrinsics": [1, 2, 3]}, SourceOptionError, "data.intrinsics"),
        ({"depth_scale": 0}, SourceOptionError, "data.depth_scale"),
        ({"camera_axes": "enu"}, SourceOptionError, "data.camera_axes"),
        ({"split_fractions": [1, 0]}, ValueError, "data.split_fractions"),
        ({"split_fractions": [0, 0, 1]}, SplitError, "the train part of .* has no frame"),
        ({"min_baseline": 0.5}, SplitError, "fewer than .*a smaller data.min_baseline"),
        (
            {"intrinsics": [1, 1, 1, 1], "colour": 3},
            SourceOptionError,
            "data.colour: not a key of data.kind='tum_rgbd'",
        ),
    ],
)
def test_bad_options_are_refused_naming_the_key(options, error, message):
    with pytest.raises(error, match=message):
        _module(SAMPLE, **{"intrinsics": SAMPLE_INTRINSICS, **options}).setup("fit")


def test_a_depth_map_of_the_wrong_type_is_refused_naming_it(tmp_path):
    folder = copy_sample(tmp_path)
    import cv2

    first = (folder / "depth.txt").read_text().splitlines()[1].split()[1]
    cv2.imwrite(str(folder / first), np.zeros((120, 160), dtype=np.uint8))
    dm = _module(folder, intrinsics=SAMPLE_INTRINSICS)
    dm.setup("fit")
    with pytest.raises(DecodeError, match=first.split("/")[-1]):
        dm.train_dataset.source.load_frame(0, 0)


def test_another_kind_refuses_the_recording_keys():
    with pytest.raises(SourceOptionError, match="data.intrinsics: not a key of data.kind='midair'"):
        M4DepthDataModule(kind="midair", intrinsics=[1, 2, 3, 4])


def test_the_config_option_composes_and_builds_the_recordings_parts():
    cfg = compose_config("train", ["data=tum_rgbd", *SAMPLE_OPTIONS, "data.image_size=[64,64]"])
    assert cfg.data.kind == "tum_rgbd" and cfg.data.schedule == "finetune"
    dm = instantiate(cfg.data)
    dm.check()
    assert len(dm.test_dataset) == 10


def test_an_edited_recording_is_read_again(tmp_path):
    folder = copy_sample(tmp_path)
    first = _module(folder, intrinsics=SAMPLE_INTRINSICS, split_fractions=[0, 0, 1], train_split=None, val_split=None)
    first.setup("test")
    lines = (folder / "rgb.txt").read_text().splitlines()
    (folder / "rgb.txt").write_text("\n".join(lines[:-10]) + "\n")  # the last 10 frames dropped
    again = _module(folder, intrinsics=SAMPLE_INTRINSICS, split_fractions=[0, 0, 1], train_split=None, val_split=None)
    again.setup("test")
    assert len(first.test_dataset) == 48 and len(again.test_dataset) == 38
