"""``require_extra``: import a package of an optional extra (``m4depthu[onnx]``, ``m4depthu[tensorflow]``),
or refuse with one line saying which extra to install."""

from __future__ import annotations

import importlib
from types import ModuleType

from m4depthu.errors import UserError


class MissingExtraError(UserError, ImportError):
    """A package of an optional extra is not installed (the message says which extra)."""


def require_extra(module: str, extra: str, purpose: str) -> ModuleType:
    """``import module``, or raise ``MissingExtraError`` naming the pip extra that provides it.

    Args:
        module: the top-level package to import, e.g. ``"onnx"``.
        extra: the extra of pyproject.toml that installs it, e.g. ``"onnx"``.
        purpose: what needs it, for the message (e.g. ``"the ONNX export"``).
    """
    try:
        return importlib.import_module(module)
    except ImportError as error:
        raise MissingExtraError(
            f'{purpose} needs the {module} package ({error}): pip install "m4depthu[{extra}]" '
            f'(in a clone: pip install -e ".[{extra}]")'
        ) from error
