"""Former home of :mod:`m4depthu.poses.keyframes` (the keyframe rule, used by data sources too).

Importing ``m4depthu.inference.keyframes`` gives that very module object.
"""

import sys

from m4depthu.poses import keyframes as _moved

sys.modules[__name__] = _moved
