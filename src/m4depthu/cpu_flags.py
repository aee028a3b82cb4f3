"""The CPU's feature flags as Linux reports them (``/proc/cpuinfo``): what the deploy paths check."""

from __future__ import annotations

from pathlib import Path


def cpu_flags(cpuinfo: str | Path = "/proc/cpuinfo") -> set[str] | None:
    """Every word of ``cpuinfo`` (its ``flags`` lines hold the features), None if it cannot be read."""
    try:
        return set(Path(cpuinfo).read_text().split())
    except OSError:
        return None


def cpu_has_flag(flag: str, cpuinfo: str | Path = "/proc/cpuinfo") -> bool | None:
    """Whether the CPU reports ``flag`` in Linux's ``/proc/cpuinfo``; None if unknown (no such file)."""
    flags = cpu_flags(cpuinfo)
    return None if flags is None else flag in flags
