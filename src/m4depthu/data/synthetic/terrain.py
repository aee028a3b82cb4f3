"""Fractal heightfield terrain (periodic, so it never ends)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .noise import sample_periodic, spectral_noise


@dataclass
class Terrain:
    """Heightfield ``altitude = h(north, east)`` in metres (altitude is up, i.e. ``-z`` in NED).

    Attributes:
        grid: (S, S) float32 heights in metres; row index along north, column along east.
        cell: grid spacing in metres.
        h_min, h_max: bounds of the heights (metres), used to bound the ray marching.
    """

    grid: np.ndarray
    cell: float
    h_min: float
    h_max: float

    @property
    def period(self) -> float:
        """Side of the periodic terrain tile in metres."""
        return self.grid.shape[0] * self.cell

    def height(self, north: np.ndarray, east: np.ndarray) -> np.ndarray:
        """Terrain altitude (metres) at world (north, east) metres; bilinear between grid nodes."""
        return sample_periodic(self.grid, east / self.cell, north / self.cell)

    def normal(self, north: np.ndarray, east: np.ndarray, eps: float = 0.5) -> np.ndarray:
        """Unit upward surface normal, shape ``north.shape + (3,)`` as (north, east, up) components."""
        dn = (self.height(north + eps, east) - self.height(north - eps, east)) / (2 * eps)
        de = (self.height(north, east + eps) - self.height(north, east - eps)) / (2 * eps)
        n = np.stack([-dn, -de, np.ones_like(dn)], axis=-1)
        return n / np.linalg.norm(n, axis=-1, keepdims=True)


def make_terrain(
    rng: np.random.Generator, size: int = 512, cell: float = 1.5, relief_m: float = 4.0, mountain_m: float = 14.0
) -> Terrain:
    """Sum of a fBm heightfield (hills, rough detail) and a smooth large-scale relief (mountains).

    Args:
        rng: randomness source.
        size: grid side in nodes (the tile is ``size * cell`` metres wide and repeats).
        cell: node spacing in metres.
        relief_m: standard deviation of the fBm part, metres.
        mountain_m: standard deviation of the large-scale part, metres.
    """
    hills = spectral_noise(rng, size, beta=3.3, low_cut=2.0)
    mountains = spectral_noise(rng, size, beta=4.0, low_cut=1.0)
    # Ridged big relief: mountains rise more sharply than valleys sink.
    mountains = np.where(mountains > 0, mountains * 1.6, mountains * 0.6)
    grid = (relief_m * hills + mountain_m * mountains).astype(np.float32)
    grid -= np.float32(np.median(grid))
    return Terrain(grid=grid, cell=cell, h_min=float(grid.min()), h_max=float(grid.max()))
