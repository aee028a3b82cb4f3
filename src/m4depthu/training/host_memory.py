"""Keep freed host memory inside the process (Linux / glibc), for CPU training.

glibc serves large blocks (autograd's activations and gradients, tens of MB each at 384x384) by
mmap and returns them to the kernel on free, so every training step faults the same memory back
in page by page, and with 2 threads each munmap also costs a cross-CPU TLB shootdown. Keeping
large blocks in the heap removes that system time for a larger peak RSS (figures, command and
machine: docs/performance.md, "Host memory kept in the process"). Inference frames allocate far
less and do not change measurably, so only CPU training applies it.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

_M_TRIM_THRESHOLD = -1  # glibc mallopt parameters (malloc.h)
_M_MMAP_MAX = -4
_TRIM_THRESHOLD_BYTES = (
    2**31 - 1
)  # the largest value mallopt's int accepts: free heap tops beyond 2 GB are still returned


def keep_freed_memory() -> bool:
    """Make this process's glibc allocator keep freed memory (no mmap for large blocks, no heap
    trimming below 2 GB of free space). Returns True when applied; False on other platforms or
    C libraries (nothing changes then). Threads and forked data-loader workers share the setting."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    mallopt = getattr(libc, "mallopt", None)
    gnu_get_libc_version = getattr(libc, "gnu_get_libc_version", None)
    if mallopt is None or gnu_get_libc_version is None:  # musl and others: no glibc semantics
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return mallopt(_M_MMAP_MAX, 0) == 1 and mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES) == 1
