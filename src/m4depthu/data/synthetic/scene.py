"""A scene = terrain + objects + texture tiles + climate, built deterministically from a seed."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .climate import Climate
from .noise import spectral_noise
from .objects import Objects
from .terrain import Terrain


@dataclass
class Scene:
    """Everything the renderer needs (world frame NED, metres).

    Attributes:
        detail: (S, S) periodic texture tile (zero mean, unit std) for high-frequency detail.
        patches: (S, S) periodic tile for low-frequency colour patches.
        clouds: (S, S) periodic tile for the clouds.
    """

    terrain: Terrain
    objects: Objects
    climate: Climate
    detail: np.ndarray
    patches: np.ndarray
    clouds: np.ndarray


def make_textures(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(detail, patches, clouds) tiles, 256 x 256 float32 each."""
    return (
        spectral_noise(rng, 256, beta=1.2, low_cut=4.0),
        spectral_noise(rng, 256, beta=2.5, low_cut=1.0),
        spectral_noise(rng, 256, beta=2.2, low_cut=2.0),
    )
