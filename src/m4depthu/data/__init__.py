"""Data loading: split CSVs, decoders, datasets, augmentation, Lightning data module.

See docs/data.md for the datasets, on-disk layouts and conventions.
"""

from m4depthu.data.base import AugmentationFlags, DatasetRootError, FrameSource
from m4depthu.data.csv_split import SplitError, list_split_files, read_split, read_split_csv, resolve_split
from m4depthu.data.datamodule import M4DepthDataModule, make_source, prepare_synthetic_midair
from m4depthu.data.decode import DecodeError
from m4depthu.data.kitti import KittiSource
from m4depthu.data.midair import MidAirSource
from m4depthu.data.tartanair import TartanAirSource
from m4depthu.data.windows import StreamingDataset, TrainingWindowDataset, WindowSampler

__all__ = [
    "AugmentationFlags",
    "DatasetRootError",
    "DecodeError",
    "FrameSource",
    "KittiSource",
    "M4DepthDataModule",
    "MidAirSource",
    "SplitError",
    "StreamingDataset",
    "TartanAirSource",
    "TrainingWindowDataset",
    "WindowSampler",
    "list_split_files",
    "make_source",
    "prepare_synthetic_midair",
    "read_split",
    "read_split_csv",
    "resolve_split",
]
