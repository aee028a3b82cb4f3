"""Each option's default is stated once in Python; the YAML configs, which Hydra needs to list every
key, state the same values (a config without a key behaves as one with conf/'s value)."""

import pytest
from omegaconf import OmegaConf

from m4depthu.cpu_threads import DEFAULT_CPU_THREADS
from m4depthu.inference.predict_options import OPTION_DEFAULTS
from m4depthu.ros.parameters import DEFAULTS as ROS_DEFAULTS
from tests.helpers import compose_config


@pytest.mark.parametrize("name", ["train", "eval", "predict"])
def test_every_config_states_the_python_cpu_threads_default(name):
    assert compose_config(name).cpu_threads == DEFAULT_CPU_THREADS


def test_predict_yaml_states_the_python_defaults_of_predict_options():
    cfg = compose_config("predict")
    for key, default in OPTION_DEFAULTS.items():
        value = OmegaConf.to_container(cfg[key]) if OmegaConf.is_config(cfg[key]) else cfg[key]
        assert value == default and type(value) is type(default), key


def test_the_ros_node_shares_predict_py_s_defaults():
    for key in ("cpu_threads", "max_pose_delay", "min_translation", "interval_coverage"):
        assert ROS_DEFAULTS[key] == OPTION_DEFAULTS[key], key
