"""`ExploreEnv`, the exploration task as a `gymnasium.Env` (registered as
``rover_sim/Explore-v0`` when Gymnasium is installed: the optional extra ``rl``).

Spaces come from `rover_sim.envs.task.ExploreTask.layout`: a `gymnasium.spaces.Dict` of
float32 Boxes with finite bounds (the model's standardised mean and its variance as a
fraction of the prior's, the sampled, has-data and rover masks and the orbital map's
layers, each (rows, cols); the budgets left and ``fitted``, 1-D), which
Stable-Baselines3 takes as it is; the action space is ``Discrete(8)``
(``action="neighbour"``) or ``Discrete(rows * cols)`` (``action="cell"``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from rover_sim.envs.task import ExploreTask

__all__ = ["ENV_ID", "ExploreEnv", "observation_space_of"]

ENV_ID = "rover_sim/Explore-v0"


def observation_space_of(task: ExploreTask) -> spaces.Dict:
    """The Gymnasium observation space of ``task`` (`ExploreTask.layout`)."""
    entries: dict[str, spaces.Space[Any]] = {}
    for key, spec in task.layout.items():
        entries[key] = spaces.Box(low=spec.low, high=spec.high, shape=spec.shape, dtype=spec.dtype)
    return spaces.Dict(entries)


class ExploreEnv(gymnasium.Env):
    """The rover explores a science field, one sample per step (`ExploreTask` has the
    options: ``action``, ``reward``, the cost weights, ``out`` and every run option).

    ``reset(seed=S)`` starts the episode ``rover-sim run --seed S`` would run (same start
    cell, noise and model seed); ``reset()`` without a seed draws the next episode's seed
    from the generator the first seeded reset made, as Gymnasium prescribes. Episodes end
    (``terminated``) on the sample count or a spent budget, never by truncation; wrap the
    environment in ``TimeLimit`` for that. ``render_mode="rgb_array"`` draws the model's
    mean and variance maps (`ExploreTask.render_rgb`); ``"human"`` opens MuJoCo's viewer
    on the drive, as ``rover-sim run --view`` does (physics mode, a display needed).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array", "human"], "render_fps": 4}

    def __init__(self, render_mode: str | None = None, **options: Any) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']} or None"
            )
        self.render_mode = render_mode
        if render_mode == "human":  # MuJoCo's live viewer, as `rover-sim run --view` (physics mode)
            options["view"] = True
        self.task = ExploreTask(**options)
        if self.task.config.mode != "physics":  # the viewer shows the drive: physics mode only
            self.metadata = {**self.metadata, "render_modes": ["rgb_array"]}
        if render_mode == "human":
            from rover_sim.records.viewer import require_viewer

            require_viewer()  # no display: one line now, not at the first reset
        self.observation_space = observation_space_of(self.task)
        self.action_space = spaces.Discrete(self.task.num_actions)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        super().reset(seed=seed)
        episode_seed = int(seed) if seed is not None else int(self.np_random.integers(2**31 - 1))
        observation = self.task.reset(episode_seed)
        info = {"seed": episode_seed, "action_mask": self.task.action_mask(), "rover_cell": self.task._rover_cell(),
                "seed_samples": self.task.seed_records}  # fmt: skip
        return observation, info

    def step(self, action: Any) -> tuple[dict[str, np.ndarray], float, bool, bool, dict[str, Any]]:
        observation, reward, terminated, info = self.task.step(action)
        return observation, reward, terminated, False, info

    def action_masks(self) -> np.ndarray:
        """(n,) bool: the actions whose target is a cell of the grid (``info["action_mask"]``),
        by the name masked-action learners (sb3-contrib's MaskablePPO) call."""
        return self.task.action_mask().astype(bool)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.task.render_rgb()
        return None

    def close(self) -> None:
        self.task.close()
        super().close()
