"""The registry of dataset kinds: ``kind`` string (``data.kind``) -> :class:`~m4depthu.data.base.FrameSource` class.

A frame source registers itself with :func:`register_source` on its class::

    @register_source("my_lidar")
    class MyLidarSource(FrameSource):
        depth_is_sparse = True
        ...

The data module (:class:`~m4depthu.data.datamodule.M4DepthDataModule`), the evaluation protocol
(:meth:`~m4depthu.evaluation.protocol.EvaluationProtocol.for_source`) and the training module look
kinds up with :func:`get_source`. The package's own sources live in :data:`BUILTIN_SOURCE_MODULES`,
imported on the first lookup (not at import time: the synthetic generator's workers import
``m4depthu.data`` and must stay light). A source defined outside the package registers when its
module is imported: a data config names that module in ``source_module``
(:func:`import_source_module`), imported before the kind is looked up. docs/data.md, "Adding a
dataset".
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

from m4depthu.errors import UserError

if TYPE_CHECKING:
    from m4depthu.data.base import FrameSource

#: Modules of the package that register the built-in dataset kinds (imported on the first lookup).
BUILTIN_SOURCE_MODULES: tuple[str, ...] = (
    "m4depthu.data.midair",
    "m4depthu.data.kitti",
    "m4depthu.data.tartanair",
    "m4depthu.data.kitti_rmvd",
    "m4depthu.data.tum_rgbd",
)

_SOURCES: dict[str, type[FrameSource]] = {}
_builtins_loaded = False

SourceClass = TypeVar("SourceClass", bound="type[FrameSource]")


class UnknownDatasetKind(UserError, ValueError):
    """A dataset kind that no registered frame source has (the message lists the registered ones)."""


class SourceModuleError(UserError, ImportError):
    """The module a data config names in ``source_module`` cannot be imported."""


def _load_builtins() -> None:
    global _builtins_loaded
    if not _builtins_loaded:
        _builtins_loaded = True  # set first: the modules call register_source while importing
        try:
            for module in BUILTIN_SOURCE_MODULES:
                importlib.import_module(module)
        except BaseException:
            _builtins_loaded = False
            raise


def register_source(kind: str) -> Callable[[SourceClass], SourceClass]:
    """Class decorator: register a :class:`~m4depthu.data.base.FrameSource` subclass as dataset ``kind``.

    Sets the class's ``kind`` attribute. Registering the same class again (a re-imported module)
    replaces the entry; another class under a taken kind is refused.

    Raises:
        TypeError: the decorated object is not a FrameSource subclass.
        ValueError: ``kind`` is empty, not a string, or registered by another class.
    """
    if not isinstance(kind, str) or not kind:
        raise ValueError(f"register_source: the dataset kind must be a non-empty string, got {kind!r}")

    def decorate(cls: SourceClass) -> SourceClass:
        from m4depthu.data.base import FrameSource

        if not (isinstance(cls, type) and issubclass(cls, FrameSource)):
            raise TypeError(f"register_source({kind!r}): {cls!r} is not a FrameSource subclass")
        taken = _SOURCES.get(kind)
        if taken is not None and (taken.__module__, taken.__qualname__) != (cls.__module__, cls.__qualname__):
            raise ValueError(
                f"register_source: dataset kind {kind!r} is already registered by "
                f"{taken.__module__}.{taken.__qualname__}; choose another kind for "
                f"{cls.__module__}.{cls.__qualname__}"
            )
        cls.kind = kind
        _SOURCES[kind] = cls
        return cls

    return decorate


def import_source_module(module: str | None) -> None:
    """Import ``module`` so that the sources it defines register: a dotted name of an importable
    module (``my_pkg.my_source``: installed, or its folder on ``PYTHONPATH``), or the path of a
    ``.py`` file (``/abs/path/my_source.py``, or relative to the working folder), which needs neither.

    None or "" does nothing. Raises :class:`SourceModuleError` naming ``data.source_module``.
    """
    if not module:
        return
    if str(module).endswith(".py"):
        _import_file(Path(str(module)).expanduser())
        return
    try:
        importlib.import_module(str(module))
    except ImportError as error:
        raise SourceModuleError(
            f"data.source_module={module!r} cannot be imported ({error}); it must be the "
            f"dotted name of an importable module that registers a frame source "
            f"(docs/data.md, 'Adding a dataset')"
        ) from error


def _import_file(path: Path) -> None:
    """Import the source file ``path`` once (as module ``m4depthu_source_<stem>``)."""
    if not path.is_file():
        raise SourceModuleError(f"data.source_module={str(path)!r}: no such file (a .py file, or a dotted module name)")
    name = f"m4depthu_source_{path.stem}"
    if name in sys.modules and getattr(sys.modules[name], "__file__", None) == str(path.resolve()):
        return
    spec = importlib.util.spec_from_file_location(name, path.resolve())
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except Exception as error:
        del sys.modules[name]
        raise SourceModuleError(f"data.source_module={str(path)!r} failed to import: {error!r}") from error


def get_source(kind: str) -> type[FrameSource]:
    """The frame source class registered as ``kind``.

    Raises:
        UnknownDatasetKind: naming ``kind`` and the registered kinds.
    """
    _load_builtins()
    try:
        return _SOURCES[kind]
    except (KeyError, TypeError):
        raise UnknownDatasetKind(
            f"unknown dataset kind {kind!r}; registered kinds: {', '.join(source_kinds())} (a source defined "
            f"outside m4depthu registers with @register_source when its module is imported: name that "
            f"module in data.source_module)"
        ) from None


def source_kinds() -> tuple[str, ...]:
    """The registered dataset kinds, sorted."""
    _load_builtins()
    return tuple(sorted(_SOURCES))


def is_registered(kind: str) -> bool:
    """Whether ``kind`` names a registered frame source."""
    _load_builtins()
    return kind in _SOURCES


class RegisteredSources(Mapping[str, "type[FrameSource]"]):
    """A read-only, live view of the registry (``kind -> class``), e.g. ``datamodule.SOURCES``."""

    def __getitem__(self, kind: str) -> type[FrameSource]:
        _load_builtins()
        return _SOURCES[kind]

    def __iter__(self) -> Iterator[str]:
        return iter(source_kinds())

    def __len__(self) -> int:
        return len(source_kinds())

    def __repr__(self) -> str:
        return f"RegisteredSources({', '.join(source_kinds())})"


def find_source_class(name: str) -> type[FrameSource] | None:
    """The registered class whose ``__name__`` is ``name`` (``"KittiSource"``), or None."""
    _load_builtins()
    return next((cls for cls in _SOURCES.values() if cls.__name__ == name), None)
