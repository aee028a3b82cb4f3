"""Former home of :mod:`m4depthu.poses.rigid` (moved below ``data/`` and ``inference/``, which both use it).

Importing ``m4depthu.inference.poses`` gives that very module object, so code written against the
old path (and a monkeypatch through it) keeps working.
"""

import sys

from m4depthu.poses import rigid as _moved

sys.modules[__name__] = _moved
