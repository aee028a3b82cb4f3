"""Keep Lightning's console output to what a user acts on.

Dropped: the "💡 Tip: ... litlogger" advertisement printed by every Trainer, the note that our
own model summary replaces Lightning's default one, and the
``isinstance(treespec, LeafSpec)`` deprecation warning that Lightning 2.6's ``_pytree`` helper
triggers on torch 2.13 at every fit. Real warnings are kept.
"""

from __future__ import annotations

import logging
import warnings

_TIP_LOGGERS = ("lightning.pytorch.utilities.rank_zero", "lightning.fabric.utilities.rank_zero")


_NOISE = ("litlogger", "Skipping setting a default `ModelSummary` callback")


class _DropLitLoggerTip(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        return not any(text in message for text in _NOISE)


_FILTER = _DropLitLoggerTip()


def quiet_lightning() -> None:
    """Install the filters (idempotent)."""
    for name in _TIP_LOGGERS:
        logger = logging.getLogger(name)
        if _FILTER not in logger.filters:
            logger.addFilter(_FILTER)
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\)` is deprecated")
