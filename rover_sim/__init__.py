"""rover-sim: a physics-backed simulator for planetary rovers that explore with active learning.

Only this package imports MuJoCo; `terrains`, `models` and `strategies` stay plain.
"""

import os as _os

# Headless rendering by default. MuJoCo and dm_control fix their GL backend when first
# imported, so this must happen before any module of this package imports them.
_os.environ.setdefault("MUJOCO_GL", "egl")
