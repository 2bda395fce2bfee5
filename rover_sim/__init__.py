"""rover-sim: a physics-backed simulator for planetary rovers that explore with active learning.

Only this package imports MuJoCo; `terrains`, `models` and `strategies` stay plain.
"""

import os as _os

# Headless rendering by default. MuJoCo and dm_control fix their GL backend when first
# imported, so this must happen before any module of this package imports them.
_os.environ.setdefault("MUJOCO_GL", "egl")

# The models' numerical mode (one set of torch kernels on every x86-64 machine) must be in
# the environment before torch's first arithmetic: importing `models` puts it there.
import models as _models  # noqa: E402, F401


def _register_environment() -> None:
    """Register ``rover_sim/Explore-v0`` with Gymnasium when it is installed (the extra
    ``rl``); the entry point is a string, so this imports nothing of the environment."""
    from importlib.util import find_spec

    if find_spec("gymnasium") is None:
        return
    from gymnasium.envs.registration import register, registry

    if "rover_sim/Explore-v0" not in registry:
        register(id="rover_sim/Explore-v0", entry_point="rover_sim.envs.gym:ExploreEnv")


_register_environment()
