"""The M4Depth+U network."""

from m4depthu.model.network import LevelState, M4DepthU, M4DepthUConfig, StreamingState

__all__ = ["LevelState", "M4DepthU", "M4DepthUConfig", "StreamingState"]
