"""Flights too short to be used: refused instead of silently left out.

A training flight gives one window per chunk of ``data.db_seq_len`` rows, so a shorter one gives
none; an evaluated flight (validation, test) streams frame by frame and its first frame is never
scored, so a 1-frame flight adds nothing (and a split of only such flights scores ``inf``);
validation windows (``data.val_seq_len``) need that many rows.
"""

from __future__ import annotations

from m4depthu.data.base import FrameSource
from m4depthu.data.csv_split import SplitError


def check_flight_lengths(source: FrameSource, needed: int, split: str, why: str) -> None:
    """Refuse ``source`` if one of its flights has fewer than ``needed`` rows.

    Args:
        source: the frames of one split.
        needed: the rows a flight of this split must have.
        split: the split's role for the message (``"train"``, ``"val"``, ``"test"``).
        why: what the rows are needed for (the config key that sets ``needed``).

    Raises:
        SplitError: naming the first short flight (its CSV file), its row count, and how many
            flights of the split are short.
    """
    short = [trajectory for trajectory in source.trajectories if len(trajectory) < needed]
    if not short:
        return
    first = short[0]
    others = (
        f" ({len(short)} of the split's {len(source.trajectories)} flights are that short)" if len(short) > 1 else ""
    )
    every = " none of its flights can be used, so" if len(short) == len(source.trajectories) else ""
    raise SplitError(
        f"the {split} split {source.split}:{every} flight {first.csv_path} has {len(first)} "
        f"frame{'s' if len(first) != 1 else ''}, fewer than the {needed} {why}{others}; "
        f"{source.short_trajectory_hint}"
    )
