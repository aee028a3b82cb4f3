"""Data loading: split CSVs, decoders, datasets, augmentation, Lightning data module.

See docs/data.md for the datasets, on-disk layouts and conventions.
"""

from __future__ import annotations

import importlib
from typing import Any

# Imported on first use (PEP 562): the synthetic generator's worker processes import
# m4depthu.data.synthetic, and an eager import of the data module here would make each of them
# import Lightning first (~7 s per worker, more than a flight takes to render).
_WHERE = {
    "AugmentationFlags": "base", "DatasetRootError": "base", "FrameSource": "base",
    "SplitError": "csv_split", "list_split_files": "csv_split", "read_split": "csv_split",
    "read_split_csv": "csv_split", "resolve_split": "csv_split",
    "M4DepthDataModule": "datamodule", "make_source": "datamodule", "prepare_synthetic_midair": "datamodule",
    "DecodeError": "decode", "KittiSource": "kitti", "MidAirSource": "midair", "TartanAirSource": "tartanair",
    "StreamingDataset": "windows", "TrainingWindowDataset": "windows", "WindowSampler": "windows",
}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    globals()[name] = value
    return value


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
