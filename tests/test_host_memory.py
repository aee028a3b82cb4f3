"""keep_freed_memory: applied on Linux/glibc, and then large blocks no longer come from mmap."""

import subprocess
import sys

import pytest

from m4depthu.training.host_memory import keep_freed_memory

PROBE = """
import ctypes, resource, sys
from m4depthu.training.host_memory import keep_freed_memory
applied = keep_freed_memory() if sys.argv[1] == "keep" else False
libc = ctypes.CDLL("libc.so.6")
libc.malloc.restype = ctypes.c_void_p
libc.free.argtypes = [ctypes.c_void_p]
size = 64 * 2**20  # a block of the size of a level-1 activation batch: mmap-served by default
faults = []
for _ in range(4):
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    block = libc.malloc(size)
    ctypes.memset(block, 1, size)
    libc.free(block)
    faults.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
print(applied, sum(faults[1:]))
"""


def _probe(mode: str) -> tuple[str, int]:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True, timeout=120)
    applied, faults = out.stdout.split()
    return applied, int(faults)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt is Linux-only")
def test_freed_blocks_are_reused_without_page_faults():
    applied, kept_faults = _probe("keep")
    if applied != "True":
        pytest.skip("not glibc")
    _, default_faults = _probe("default")
    # 3 x 64 MB = 49k pages after the first block: faulted in again each time by default,
    # reused in place when kept
    assert default_faults > 40_000
    assert kept_faults < 1_000


def test_other_platforms_are_left_alone(monkeypatch):
    monkeypatch.setattr(sys, "platform", "darwin")
    assert keep_freed_memory() is False


def test_keep_freed_memory_only_for_cpu_training():
    import torch

    from m4depthu.training.run import _trains_on_cpu
    from tests.helpers import compose_config

    assert _trains_on_cpu(compose_config("train", ["trainer=cpu"]))
    assert not _trains_on_cpu(compose_config("train", ["trainer=gpu"]))
    assert _trains_on_cpu(compose_config("train")) == (not torch.cuda.is_available())
