"""Every ``experiment=`` preset runs, not only composes (lightning-hydra-template's test_experiments):
each file of conf/experiment/ is trained with ``trainer.fast_dev_run`` on the embedded synthetic
flights at 64x64 through ``fit_and_test``, and may set only keys the configuration knows.

A preset on Mid-Air (``data=midair`` and its climates) keeps data/midair.yaml's options (Mid-Air
augmentations, batch, sequence lengths) and schedule; only where the frames come from is replaced by
the synthetic Mid-Air-format set, generated into data_cache/ on first use. A GPU trainer runs on
the CPU where the machine has no GPU.
"""

from __future__ import annotations

import json
import math
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig, OmegaConf, open_dict

from m4depthu.training.run import fit_and_test
from m4depthu.training.run_record_callback import RUN_RECORD_FILE
from tests.data.recordings import SAMPLE_OPTIONS
from tests.helpers import CONF, compose_config, compose_train

EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))

# What of data/synthetic.yaml replaces a Mid-Air preset's frames: where they are (and how to
# generate them), and its validation flights (data/midair.yaml's traj_0013 is not in the synthetic set).
FRAME_SOURCE_KEYS = ("root", "train_split", "val_split", "test_split", "val_trajectories", "synthetic")

# A 4-level network of few channels, for short runs (the presets set no network option).
SMALL_NET = ("model.net.levels=4", "+model.net.encoder_channels=[8,8,8,16]")

# Lightning's fast_dev_run: this many training, validation and test batches, no checkpoint. Two, so
# that validation and test each score one frame (a flight's first frame has no estimate).
FAST_DEV_BATCHES = 2


def choices(overrides: list[str]) -> DictConfig:
    """The option each config group got (``hydra.runtime.choices``) in ``train`` composed with ``overrides``."""
    return compose_config("train", overrides, return_hydra_config=True).hydra.runtime.choices


def on_synthetic_flights(cfg: DictConfig, data_choice: str) -> None:
    """Point a preset's data at the synthetic Mid-Air-format flights (in place); fail, naming the
    option, for a training set without a tiny stand-in."""
    if cfg.data.kind == "tum_rgbd":  # a recording: the real sample the tests carry is its stand-in
        return
    if cfg.data.kind != "midair":
        pytest.fail(
            f"data={data_choice} (kind {cfg.data.kind}): no synthetic stand-in for this training set; "
            f"add one to tests/test_configs.py"
        )
    if data_choice == "synthetic":
        return
    synthetic = OmegaConf.to_container(compose_train(Path(cfg.paths.output_dir)).data, resolve=True)  # data=synthetic
    with open_dict(cfg):
        for key in FRAME_SOURCE_KEYS:
            cfg.data[key] = synthetic[key]


def fast_dev_run_config(tmp_path: Path, name: str) -> DictConfig:
    """``experiment=<name>`` as train.py composes it, made tiny: 64x64 frames, batch 2, a small
    network, CSV logs, no loader workers, ``trainer.fast_dev_run``, the synthetic flights and the
    CPU where there is no GPU."""
    overrides = [
        f"experiment={name}",
        f"trainer.fast_dev_run={FAST_DEV_BATCHES}",
        "data.num_workers=0",
        "data.persistent_workers=false",
        *SMALL_NET,
    ]
    if not torch.cuda.is_available():
        overrides.append("trainer.accelerator=cpu")
    if choices([f"experiment={name}"]).data == "tum_rgbd":  # the sample, a small start
        from m4depthu.model.checkpoint import save_network
        from m4depthu.model.network import M4DepthU

        start = tmp_path.parent / f"{tmp_path.name}_start.ckpt"  # outside the run folder, which must hold no .ckpt
        save_network(M4DepthU(levels=4, encoder_channels=(8, 8, 8, 16)), start)
        # the sample's 48 frames barely move: every frame, so that each part has several
        overrides += [*SAMPLE_OPTIONS, f"model.init_weights={start}", "data.min_baseline=0"]
    cfg = compose_train(tmp_path, *overrides)
    on_synthetic_flights(cfg, choices([f"experiment={name}"]).data)
    return cfg


@pytest.mark.slow
@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_trains_validates_and_tests_with_fast_dev_run(name, tmp_path):
    cfg = fast_dev_run_config(tmp_path, name)
    assert cfg.task_name == name  # the preset's own, not the default run's
    result = fit_and_test(cfg)

    assert math.isfinite(result.test_metrics["AbsRel"]), result.test_metrics
    assert result.test_metrics["num_images"] == FAST_DEV_BATCHES - 1  # each test batch is one frame, the first unscored
    assert result.best_checkpoint is None and result.best_score is None  # fast_dev_run saves no checkpoint
    assert not list(tmp_path.rglob("*.ckpt")), sorted(tmp_path.rglob("*.ckpt"))

    written = OmegaConf.load(tmp_path / "config.yaml")
    assert written.task_name == name and written.trainer.fast_dev_run == FAST_DEV_BATCHES
    assert written.loss == OmegaConf.create(OmegaConf.to_container(cfg.loss, resolve=True))
    record = json.loads((tmp_path / RUN_RECORD_FILE).read_text())
    assert record["task_name"] == name and record["run.num_parameters"] > 0
    assert json.loads((tmp_path / "test_metrics.json").read_text())["AbsRel"] == pytest.approx(
        result.test_metrics["AbsRel"]
    )
    assert (tmp_path / "test_metrics.md").is_file()
    if cfg.test_baselines:  # the cpu_* presets: the untrained network's row beside the trained one
        rows = 2 + bool(cfg.constant_baseline)  # finetune: and a constant depth
        assert len(json.loads((tmp_path / "test_baselines.json").read_text())) == rows


def leaf_keys(node: object, prefix: str = "") -> Iterator[str]:
    """The dotted keys of ``node``'s leaves (a list, a null or a value is a leaf)."""
    if isinstance(node, dict):
        for key, value in node.items():
            yield from leaf_keys(value, f"{prefix}{key}.")
    else:
        yield prefix.rstrip(".")


def unknown_keys(preset: dict, known: dict) -> list[str]:
    """The keys of ``preset`` that ``known`` does not have; below a key that ``known`` holds as a
    null or a value (``data.augmentations: null``), any dict is accepted."""
    unknown = []
    for key in leaf_keys(preset):
        node: object = known
        for part in key.split("."):
            if not isinstance(node, dict):
                break
            if part not in node:
                unknown.append(key)
                break
            node = node[part]
    return unknown


def keys_only_the_preset_has(name: str, conf_dir: Path = CONF) -> list[str]:
    """The keys of ``train`` composed with ``experiment=<name>`` that the same group choices
    without the preset lack: keys the preset itself added, which no config group defines."""
    with initialize_config_dir(config_dir=str(conf_dir), version_base="1.3"):
        with_preset = OmegaConf.to_container(compose("train", [f"experiment={name}"], return_hydra_config=True))
        chosen = with_preset.pop("hydra")["runtime"]["choices"]
        groups = [
            f"{group}={option}"
            for group, option in chosen.items()
            if option is not None and group != "experiment" and not group.startswith("hydra")
        ]
        without = OmegaConf.to_container(compose("train", groups))
    return unknown_keys(with_preset, without)


@pytest.mark.parametrize("name", EXPERIMENTS)
def test_every_experiment_sets_only_keys_the_configuration_has(name):
    """Hydra adds a misspelt key of a preset (``trainer.max_step``, ``test_baseline``) without a
    word. The fast_dev_run above fails on one that is passed to a constructor (the Trainer, the
    data module, the optimizer); this catches those that nothing would read."""
    unknown = keys_only_the_preset_has(name)
    assert unknown == [], (
        f"conf/experiment/{name}.yaml sets {unknown}, which no config group has: "
        f"a misspelt key, or one that belongs in its group's file first"
    )


@pytest.mark.slow
def test_a_misspelt_key_in_a_preset_is_found(tmp_path):
    conf = tmp_path / "conf"
    shutil.copytree(CONF, conf)
    preset = conf / "experiment" / "cpu_urho.yaml"
    preset.write_text(preset.read_text() + "trainer:\n  max_step: 5\ntest_baseline: false\n")
    assert sorted(keys_only_the_preset_has("cpu_urho", conf)) == ["test_baseline", "trainer.max_step"]
    assert keys_only_the_preset_has("cpu_uz", conf) == []  # its sibling, unchanged


def test_unknown_keys_finds_a_misspelt_key_at_any_depth():
    known = {"trainer": {"max_steps": 3}, "data": {"augmentations": None}, "tags": ["a"]}
    assert (
        unknown_keys({"trainer": {"max_steps": 5}, "data": {"augmentations": {"color": True}}, "tags": ["b"]}, known)
        == []
    )
    assert unknown_keys({"trainer": {"max_step": 5}, "test_baseline": True}, known) == [
        "trainer.max_step",
        "test_baseline",
    ]
