"""Climates: Mid-Air folder names, trajectory numbering and the colour palette of each."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Climate:
    """One Mid-Air-like climate.

    Attributes:
        set_name: Mid-Air top folder (``Kite_training`` or ``PLE_training``).
        name: climate folder name.
        first_traj: number of its first trajectory (Mid-Air: sunny 0, ..., fall 4000, ...).
        fog_m: distance (metres) at which fog has covered 63 % of the colour.
    Colours are linear-ish RGB in [0, 1].
    """

    set_name: str
    name: str
    first_traj: int
    grass: tuple = (0.30, 0.45, 0.15)
    grass_dry: tuple = (0.55, 0.52, 0.25)
    rock: tuple = (0.45, 0.42, 0.40)
    snow: tuple = (0.92, 0.93, 0.96)
    snow_line: float = 0.75
    sky_zenith: tuple = (0.25, 0.45, 0.85)
    sky_horizon: tuple = (0.70, 0.80, 0.92)
    cloud: tuple = (1.0, 1.0, 1.0)
    cloud_cover: float = 0.35
    sun_dir_neu: tuple = (0.4, 0.5, 0.77)  # towards the sun, (north, east, up)
    sun: float = 0.85
    ambient: float = 0.35
    fog_m: float = 350.0
    foliage: tuple = field(default=((0.10, 0.30, 0.08), (0.16, 0.38, 0.10), (0.08, 0.24, 0.10)))
    walls: tuple = field(default=((0.80, 0.75, 0.65), (0.70, 0.35, 0.25), (0.85, 0.85, 0.82), (0.50, 0.50, 0.55)))
    roof: tuple = (0.45, 0.20, 0.15)

    @property
    def foliage_palette(self) -> np.ndarray:
        return np.asarray(self.foliage, dtype=np.float64)

    @property
    def wall_palette(self) -> np.ndarray:
        return np.asarray(self.walls, dtype=np.float64)


CLIMATES: dict[str, Climate] = {
    "sunny": Climate("Kite_training", "sunny", 0),
    "sunset": Climate(
        "Kite_training",
        "sunset",
        1000,
        grass=(0.35, 0.38, 0.12),
        sky_zenith=(0.30, 0.30, 0.60),
        sky_horizon=(0.95, 0.60, 0.35),
        cloud=(1.0, 0.75, 0.55),
        sun_dir_neu=(0.9, 0.2, 0.25),
        sun=0.9,
        ambient=0.3,
    ),
    "foggy": Climate(
        "Kite_training",
        "foggy",
        2000,
        sky_zenith=(0.70, 0.72, 0.75),
        sky_horizon=(0.78, 0.79, 0.80),
        cloud_cover=0.0,
        sun=0.45,
        ambient=0.55,
        fog_m=90.0,
    ),
    "cloudy": Climate(
        "Kite_training",
        "cloudy",
        3000,
        sky_zenith=(0.45, 0.50, 0.58),
        sky_horizon=(0.72, 0.74, 0.78),
        cloud=(0.85, 0.86, 0.88),
        cloud_cover=0.8,
        sun=0.5,
        ambient=0.5,
        fog_m=250.0,
    ),
    "fall": Climate(
        "PLE_training",
        "fall",
        4000,
        grass=(0.45, 0.38, 0.15),
        grass_dry=(0.55, 0.35, 0.15),
        sky_zenith=(0.40, 0.50, 0.70),
        sky_horizon=(0.80, 0.78, 0.72),
        cloud_cover=0.55,
        sun_dir_neu=(-0.5, 0.6, 0.6),
        sun=0.7,
        ambient=0.4,
        fog_m=180.0,
        foliage=((0.70, 0.30, 0.05), (0.80, 0.55, 0.10), (0.55, 0.15, 0.05), (0.25, 0.35, 0.10)),
    ),
    "spring": Climate(
        "PLE_training",
        "spring",
        5000,
        grass=(0.35, 0.55, 0.18),
        foliage=((0.25, 0.55, 0.15), (0.85, 0.75, 0.80), (0.20, 0.45, 0.12)),
    ),
    "winter": Climate(
        "PLE_training",
        "winter",
        6000,
        grass=(0.85, 0.87, 0.90),
        grass_dry=(0.75, 0.76, 0.78),
        snow_line=0.0,
        sky_zenith=(0.60, 0.65, 0.75),
        sky_horizon=(0.85, 0.87, 0.90),
        cloud_cover=0.7,
        sun=0.5,
        ambient=0.5,
        fog_m=200.0,
        foliage=((0.10, 0.22, 0.12), (0.75, 0.78, 0.80)),
    ),
}
