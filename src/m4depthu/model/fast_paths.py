"""The network's fast paths, behind one switch.

Each fast path computes the same values as the plain formulation next to it (equality tests in
tests/test_fast_paths.py and tests/test_cost_volumes_backward.py); they exist for speed only
(docs/performance.md). Code reads ``FAST_PATHS.<name>`` at call time; tests and benches switch
paths off for a block with ``fast_paths(...)`` instead of assigning module globals::

    with fast_paths(fuse_on_cpu=False):        # one path off
        ...
    with fast_paths(**ALL_OFF):                # the plain formulations everywhere
        ...
"""

from __future__ import annotations

import contextlib
import dataclasses
from collections.abc import Iterator


@dataclasses.dataclass
class FastPaths:
    """Which fast paths are on (all by default)."""

    #: SNCV as shifted-product sums (the plain formulation stacks 49 shifted copies at once).
    sncv_shifted_products: bool = True
    #: Hand-written backward of the SNCV (autograd of the plain formulation otherwise).
    sncv_custom_backward: bool = True
    #: Hand-written backward of the PSCV correlation.
    pscv_custom_backward: bool = True
    #: Hand-written backward of the domain-invariant normalisation (DINL).
    dinl_custom_backward: bool = True
    #: Encoder in channels-last memory format when training on CPU.
    train_channels_last_on_cpu: bool = True
    #: Refiner input in channels-last memory format on CPU.
    refiner_channels_last_on_cpu: bool = True
    #: Convolution + LeakyReLU as one oneDNN call at inference on CPU.
    fuse_on_cpu: bool = True


FAST_PATHS = FastPaths()

#: ``fast_paths(**ALL_OFF)``: every plain formulation.
ALL_OFF: dict[str, bool] = {f.name: False for f in dataclasses.fields(FastPaths)}


@contextlib.contextmanager
def fast_paths(**switches: bool) -> Iterator[FastPaths]:
    """Set the named fast paths for the block, then restore the previous settings.

    Raises:
        TypeError: an unknown name (the known ones are listed).
    """
    known = {f.name for f in dataclasses.fields(FastPaths)}
    unknown = sorted(set(switches) - known)
    if unknown:
        raise TypeError(f"unknown fast paths {unknown}; known: {sorted(known)}")
    saved = dataclasses.asdict(FAST_PATHS)
    try:
        for name, value in switches.items():
            setattr(FAST_PATHS, name, bool(value))
        yield FAST_PATHS
    finally:
        for name, value in saved.items():
            setattr(FAST_PATHS, name, value)
