"""data.source_module may name a .py file: a source of your own needs no package and no PYTHONPATH."""

from __future__ import annotations

import pytest

from m4depthu.data import registry

SOURCE = """
from m4depthu.data.base import FrameSource
from m4depthu.data.registry import register_source


@register_source("from_a_file")
class FromAFile(FrameSource):
    depth_is_sparse = True
"""


def test_a_source_file_registers_its_kind(tmp_path):
    path = tmp_path / "my_source.py"
    path.write_text(SOURCE)
    registry.import_source_module(str(path))
    registry.import_source_module(str(path))  # a second import of the same file is a no-op
    assert registry.get_source("from_a_file").depth_is_sparse


def test_a_missing_or_broken_file_is_named(tmp_path):
    with pytest.raises(registry.SourceModuleError, match="no such file"):
        registry.import_source_module(str(tmp_path / "absent.py"))
    broken = tmp_path / "broken.py"
    broken.write_text("import not_a_module_anywhere\n")
    with pytest.raises(registry.SourceModuleError, match="broken.py' failed to import: .*not_a_module_anywhere"):
        registry.import_source_module(str(broken))
