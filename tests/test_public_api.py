"""``from m4depthu import ...``: the names README.md and docs/ show, lazily imported from their subpackages."""

import importlib
import re
import subprocess
import sys

import pytest

import m4depthu
from tests.helpers import REPO

# name -> the subpackage path a user could import it from as well
SUBPACKAGE_PATHS = {
    "M4DepthU": "m4depthu.model",
    "load_reference_weights": "m4depthu.model.reference_weights",
    "Predictor": "m4depthu.inference",
    "load_poses": "m4depthu.inference",
    "relative_motions": "m4depthu.poses.rigid",
    "integrate_motions": "m4depthu.poses.rigid",
    "ProbabilisticDepthLoss": "m4depthu.losses.probabilistic",
    "RelativeParallaxLoss": "m4depthu.losses.relative",
    "EigenDepthMetrics": "m4depthu.metrics.depth",
    "SparsificationAuSE": "m4depthu.metrics.sparsification",
    "RobustMVDAuSE": "m4depthu.metrics.robustmvd",
    "CalibrationMetrics": "m4depthu.metrics.calibration",
    "EvaluationProtocol": "m4depthu.evaluation.protocol",
    "generate_synthetic_midair": "m4depthu.data.synthetic",
}


def test_all_lists_exactly_the_lazily_imported_names():
    assert sorted(m4depthu.__all__) == sorted(m4depthu._WHERE) and len(set(m4depthu.__all__)) == len(m4depthu.__all__)


@pytest.mark.parametrize("name", m4depthu.__all__)
def test_every_public_name_is_the_object_of_its_subpackage(name):
    value = getattr(m4depthu, name)
    module = importlib.import_module(m4depthu._WHERE[name])
    assert value is getattr(module, name)
    assert name in dir(m4depthu)


@pytest.mark.parametrize("name, path", sorted(SUBPACKAGE_PATHS.items()))
def test_the_documented_names_are_public_and_equal_their_deep_paths(name, path):
    assert name in m4depthu.__all__
    imported = getattr(__import__("m4depthu", fromlist=[name]), name)  # from m4depthu import <name>
    assert imported is getattr(importlib.import_module(path), name)


def test_every_from_m4depthu_import_line_of_the_docs_imports():
    lines = []
    for page in [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]:
        lines += re.findall(r"^from m4depthu import ([A-Za-z_, ]+)$", page.read_text(), flags=re.MULTILINE)
    assert lines, "README.md shows from m4depthu import ..."
    for names in lines:
        for name in (n.strip() for n in names.split(",")):
            assert name in m4depthu.__all__, f"docs import {name} from m4depthu, which does not export it"


def test_an_unknown_name_raises_attribute_error_and_submodules_still_import():
    with pytest.raises(AttributeError, match="has no attribute 'NoSuchThing'"):
        m4depthu.NoSuchThing  # noqa: B018
    from m4depthu import run_folders  # a submodule, not a public name

    assert run_folders.__name__ == "m4depthu.run_folders"


def test_import_m4depthu_is_cheap_and_keeps_the_config_resolvers():
    code = (
        "import sys\n"
        "from omegaconf import OmegaConf\n"
        "import m4depthu\n"
        "heavy = sorted(m for m in ('torch', 'lightning', 'm4depthu.model', 'm4depthu.inference', 'm4depthu.losses',"
        " 'm4depthu.metrics') if m in sys.modules)\n"
        "print(heavy, OmegaConf.has_resolver('m4depthu_or'))\n"
        "m4depthu.Predictor\n"
        "print('m4depthu.inference' in sys.modules)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=REPO, check=False
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split("\n")[:2] == ["[] True", "True"]
