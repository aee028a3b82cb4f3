"""The dataset registry (m4depthu.data.registry) and the evaluation rules the built-in sources declare."""

from __future__ import annotations

import pytest

import m4depthu.data as data_package
from m4depthu.data import registry
from m4depthu.data.base import FrameSource
from m4depthu.data.datamodule import SOURCES, M4DepthDataModule, make_source
from m4depthu.evaluation.protocol import EvaluationProtocol, EvaluationRules

BUILTIN = {
    "midair": "MidAirSource",
    "kitti": "KittiSource",
    "tartanair": "TartanAirSource",
    "kitti_rmvd": "KittiRMVDSource",
}


def test_builtin_kinds_are_registered_by_their_classes():
    assert set(BUILTIN) <= set(registry.source_kinds())
    for kind, name in BUILTIN.items():
        cls = registry.get_source(kind)
        assert cls.__name__ == name and cls.kind == kind
        assert getattr(data_package, name) is cls  # from m4depthu.data import KittiSource, ...


def test_sources_is_a_read_only_view_of_the_registry():
    assert dict(SOURCES) == {kind: registry.get_source(kind) for kind in registry.source_kinds()}
    with pytest.raises(TypeError):
        SOURCES["midair"] = FrameSource  # type: ignore[index]


def test_unknown_kinds_are_named_with_the_registered_ones(tmp_path):
    for call in (
        lambda: registry.get_source("lidar9"),
        lambda: M4DepthDataModule(kind="lidar9"),
        lambda: M4DepthDataModule(kind="midair", val_kind="lidar9"),
        lambda: make_source("lidar9", tmp_path, tmp_path),
        lambda: EvaluationProtocol.for_source("lidar9"),
    ):
        with pytest.raises(
            ValueError,
            match=r"unknown dataset kind 'lidar9'; registered kinds: (.*, )?kitti, kitti_rmvd, midair, tartanair",
        ):
            call()


def test_a_kind_is_registered_once(monkeypatch):
    monkeypatch.setattr(registry, "_SOURCES", dict(registry._SOURCES))

    @registry.register_source("test_only_kind")
    class First(FrameSource):
        pass

    assert registry.get_source("test_only_kind") is First and First.kind == "test_only_kind"
    with pytest.raises(
        ValueError, match=r"'test_only_kind' is already registered by .*First; choose another kind for .*Second"
    ):

        @registry.register_source("test_only_kind")
        class Second(FrameSource):
            pass

    with pytest.raises(TypeError, match="not a FrameSource subclass"):
        registry.register_source("test_other_kind")(dict)


@pytest.mark.parametrize("kind", sorted(BUILTIN))
def test_builtin_sources_give_the_rules_their_names_gave(kind):
    """Behaviour kept: the rules of each built-in source are the reference's name rule's."""
    by_source, by_name = EvaluationProtocol.for_source(kind), EvaluationProtocol.from_dataset_name(kind)
    for option in (
        "kitti_like",
        "kitti_stride",
        "max_depth",
        "min_depth",
        "ause_stride",
        "ause_downscale",
        "skip_new_traj",
    ):
        assert getattr(by_source, option) == getattr(by_name, option), option
    assert by_source.kitti_like == ("kitti" in kind) == registry.get_source(kind).depth_is_sparse


def test_explicit_options_replace_the_source_rules():
    protocol = EvaluationProtocol.for_source("kitti", kitti_stride=1, max_depth=50.0)
    assert protocol.kitti_like and protocol.kitti_stride == 1 and protocol.max_depth == 50.0


def test_rules_out_of_range_name_the_class_attribute(monkeypatch):
    from m4depthu.data.kitti import KittiSource

    monkeypatch.setattr(KittiSource, "scored_frame_stride", 0)
    with pytest.raises(ValueError, match=r"KittiSource.scored_frame_stride=0: expected an integer >= 1"):
        EvaluationRules.of_source("kitti")
    monkeypatch.setattr(KittiSource, "scored_frame_stride", 4)
    monkeypatch.setattr(KittiSource, "max_eval_depth", 0.0)
    with pytest.raises(ValueError, match=r"KittiSource: need 0 <= min_eval_depth < max_eval_depth"):
        EvaluationRules.of_source(KittiSource)
