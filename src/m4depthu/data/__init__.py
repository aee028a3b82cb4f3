"""Data loading: split CSVs, decoders, datasets, augmentation, Lightning data module.

See docs/data.md for the datasets, on-disk layouts and conventions.
"""

from __future__ import annotations

import importlib
from typing import Any

# Imported on first use (PEP 562): the synthetic generator's worker processes import
# m4depthu.data.synthetic, and an eager import of the data module here would make each of them
# import Lightning first (~7 s per worker, more than a flight takes to render). The frame source
# classes are not listed: any registered source is found by its class name (KittiSource, ...)
# through the registry (m4depthu.data.registry), so a new dataset needs no entry here.
_WHERE = {
    "AugmentationFlags": "base",
    "DatasetRootError": "base",
    "FrameSource": "base",
    "SplitError": "csv_split",
    "list_split_files": "csv_split",
    "read_split": "csv_split",
    "read_split_csv": "csv_split",
    "resolve_split": "csv_split",
    "M4DepthDataModule": "datamodule",
    "make_source": "datamodule",
    "prepare_synthetic_midair": "datamodule",
    "DecodeError": "decode",
    "StreamingDataset": "windows",
    "TrainingWindowDataset": "windows",
    "WindowSampler": "windows",
    "register_source": "registry",
    "get_source": "registry",
    "source_kinds": "registry",
    "UnknownDatasetKind": "registry",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    else:
        from m4depthu.data.registry import find_source_class

        value = find_source_class(name) if name.endswith("Source") else None
        if value is None:
            raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


__all__ = [
    "AugmentationFlags",
    "DatasetRootError",
    "DecodeError",
    "FrameSource",
    "KittiRMVDSource",
    "KittiSource",
    "M4DepthDataModule",
    "MidAirSource",
    "SplitError",
    "StreamingDataset",
    "TartanAirSource",
    "TrainingWindowDataset",
    "UnknownDatasetKind",
    "WindowSampler",
    "get_source",
    "list_split_files",
    "make_source",
    "prepare_synthetic_midair",
    "read_split",
    "read_split_csv",
    "register_source",
    "resolve_split",
    "source_kinds",
]
