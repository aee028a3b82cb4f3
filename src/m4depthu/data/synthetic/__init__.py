"""Procedural synthetic drone flights written in Mid-Air's on-disk format (the default dataset).

``generate_synthetic_midair(root)`` renders terrain + trees + buildings + sky along smooth 6-DoF
flights and writes colour JPEGs, float16 disparity PNGs and ``sensor_records.hdf5`` exactly as
Mid-Air lays them out, so the Mid-Air split generator and loader read it unchanged. See
docs/synthetic.md.
"""

from .climate import CLIMATES, Climate
from .generate import MARKER_NAME, frame_indices, generate_synthetic_midair, trajectory_scene
from .render import SKY_DEPTH_M, render
from .writer import decode_disparity, encode_disparity

__all__ = [
    "CLIMATES",
    "Climate",
    "MARKER_NAME",
    "SKY_DEPTH_M",
    "decode_disparity",
    "encode_disparity",
    "frame_indices",
    "generate_synthetic_midair",
    "render",
    "trajectory_scene",
]
