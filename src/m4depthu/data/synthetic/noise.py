"""Periodic band-limited noise tiles (spectral synthesis) and their bilinear sampling.

A tile is a square 2-D float32 array that wraps around at its borders, so sampling it at any real
coordinate gives a seamless, infinite pattern. Everything here is vectorised numpy.
"""

from __future__ import annotations

import numpy as np


def spectral_noise(rng: np.random.Generator, size: int, beta: float, low_cut: float = 1.0) -> np.ndarray:
    """Periodic fractal noise with power spectrum ``1 / f**beta`` (fBm for beta in (1, 3)).

    Args:
        rng: source of randomness.
        size: tile side in texels.
        beta: spectral exponent; 2 gives natural-looking terrain, 0 white noise.
        low_cut: frequencies below this (in cycles per tile) are removed.

    Returns:
        (size, size) float32, zero mean, unit standard deviation.
    """
    fy = np.fft.fftfreq(size)[:, None] * size
    fx = np.fft.rfftfreq(size)[None, :] * size
    f = np.sqrt(fx * fx + fy * fy)
    amp = np.where(f >= low_cut, np.maximum(f, 1e-6) ** (-beta / 2.0), 0.0)
    spec = amp * (rng.standard_normal(f.shape) + 1j * rng.standard_normal(f.shape))
    tile = np.fft.irfft2(spec, s=(size, size))
    tile = (tile - tile.mean()) / (tile.std() + 1e-12)
    return tile.astype(np.float32)


def sample_periodic(tile: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear sample of a periodic tile at continuous texel coordinates.

    Args:
        tile: (S, S) array; texel (i, j) sits at coordinates (u=j, v=i).
        u, v: arrays of equal shape, texel units (any real value, wraps around).

    Returns:
        Array of the shape of ``u``, float32.
    """
    size = tile.shape[0]
    u0 = np.floor(u)
    v0 = np.floor(v)
    fu = (u - u0).astype(np.float32)
    fv = (v - v0).astype(np.float32)
    if size & (size - 1) == 0:  # power of two: wrap with a bit mask (faster than %)
        m = size - 1
        i0 = v0.astype(np.int32) & m
        j0 = u0.astype(np.int32) & m
        i1 = (i0 + 1) & m
        j1 = (j0 + 1) & m
    else:
        i0 = v0.astype(np.int64) % size
        j0 = u0.astype(np.int64) % size
        i1 = (i0 + 1) % size
        j1 = (j0 + 1) % size
    r0 = i0 * size
    r1 = i1 * size
    flat = tile.ravel()
    a = flat[r0 + j0]
    b = flat[r0 + j1]
    c = flat[r1 + j0]
    d = flat[r1 + j1]
    top = a + (b - a) * fu
    bot = c + (d - c) * fu
    return top + (bot - top) * fv
