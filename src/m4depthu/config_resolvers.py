"""OmegaConf resolvers used by conf/ (imported by every entry point before Hydra composes)."""

from __future__ import annotations

from omegaconf import OmegaConf


def folder_name(text: str, limit: int = 120) -> str:
    """A safe, bounded folder name for a sweep job (resolver ``m4depthu_dirname``)."""
    return text.replace("/", "_")[:limit] or "default"


OmegaConf.register_new_resolver("m4depthu_dirname", folder_name, replace=True)
