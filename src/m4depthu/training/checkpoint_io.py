"""Lightning checkpoints written atomically in their own folder.

Lightning's default writer serialises into memory and then writes through fsspec, which can land
a truncated file under the final name when the disk fills up (or move a temporary file across
file systems). ``AtomicCheckpointIO`` writes beside the destination, fsyncs and renames
(``m4depthu.result_files``): a failed save leaves the previous checkpoint of that name intact.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from lightning.pytorch.plugins.io import TorchCheckpointIO

from m4depthu import result_files


class AtomicCheckpointIO(TorchCheckpointIO):
    """``TorchCheckpointIO`` whose local saves are atomic; remote URLs keep Lightning's writer."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path: str | Path, storage_options: Any | None = None) -> None:
        if storage_options is not None or "://" in str(path):
            return super().save_checkpoint(checkpoint, path, storage_options)
        result_files.save_torch(checkpoint, path)
