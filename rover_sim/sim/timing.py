"""The physics step's default and limit, apart from the scene so that checking a run's
options needs no MuJoCo."""

__all__ = ["DEFAULT_TIMESTEP_S", "MAX_TIMESTEP_S"]

#: Physics step (s). Doubling it moves a run's stops by millimetres but changes its wheel
#: slip and motor energy by several per cent (`scripts/bench_physics.py` measures this).
DEFAULT_TIMESTEP_S = 0.005
#: Largest step accepted: the contacts' default time constant (20 ms) needs at least two
#: steps per time constant to stay a soft spring-damper rather than a clamped one.
MAX_TIMESTEP_S = 0.01
