"""conf/data/_base/dataset.yaml: every data option starts from it, and a new option needs no more
than its kind, root and splits."""

from __future__ import annotations

import pytest
from hydra.utils import instantiate
from omegaconf import OmegaConf

from m4depthu.data.datamodule import M4DepthDataModule
from tests.helpers import CONF, compose_config

BASE = OmegaConf.load(CONF / "data" / "_base" / "dataset.yaml")
DATA_OPTIONS = sorted(p.stem for p in (CONF / "data").glob("*.yaml"))


@pytest.mark.parametrize("primary", ["train", "eval"])
@pytest.mark.parametrize("name", DATA_OPTIONS)
def test_every_data_option_has_the_base_keys_and_sets_kind_and_root(name, primary):
    overrides = [f"data={name}"] + (["ckpt_path=unused"] if primary == "eval" else [])
    data = compose_config(primary, overrides).data
    assert set(BASE) <= set(data), sorted(set(BASE) - set(data))
    assert not OmegaConf.is_missing(data, "kind") and not OmegaConf.is_missing(data, "root"), name
    # the options keep the base's module unless they need another data module
    assert data._target_ == BASE._target_ or name == "kitti_rmvd"


def test_the_base_is_not_a_dataset():
    """Its kind and root are mandatory: an option that forgets them fails naming the key."""
    assert OmegaConf.is_missing(BASE, "kind") and OmegaConf.is_missing(BASE, "root")
    assert "_base" not in DATA_OPTIONS


def test_an_option_with_only_kind_root_and_split_builds_a_data_module(tmp_path):
    conf = tmp_path / "conf"
    (conf / "data").mkdir(parents=True)
    (conf / "data" / "plain.yaml").write_text(
        "defaults:\n  - _base/dataset@_here_\n  - _self_\n\nkind: tartanair\nroot: /nowhere\ntest_split: "
        "/nowhere/split\n"
    )
    data = compose_config("train", [f"hydra.searchpath=[file://{conf}]", "data=plain"]).data
    datamodule = instantiate(data)
    assert isinstance(datamodule, M4DepthDataModule)
    assert (datamodule.kind, datamodule.seq_len, datamodule.db_seq_len, datamodule.batch_size) == ("tartanair", 4, 8, 3)
    assert datamodule.image_size is None and datamodule.train_split is None and datamodule.seed == 42
