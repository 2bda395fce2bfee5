"""The exploration task behind both environments: one `rover_sim.runs.run.Run` per
episode, stepped with an agent's actions instead of a strategy's proposals.

`ExploreTask` knows nothing of Gymnasium or dm_env: it turns an action into a waypoint,
steps the run's `rover_sim.episode.Episode` (the loop `rover-sim run` drives), and hands
back the observation as arrays, a reward and whether the run is over. `OBSERVATION_KEYS`
and `ExploreTask.layout` define the observation once; `rover_sim.envs.gym` and
`rover_sim.envs.dm` derive their spaces and specs from it.

The lattice is the terrain's planning grid, (rows, cols), row 0 the southern edge and
column 0 the western, so ``array[row, col]``; cells the map has no data for are absent
from the grid and read as ``has_data`` 0.
"""

from __future__ import annotations

import dataclasses
import math
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from rover_sim.episode.budget import ENERGY_TERMS
from rover_sim.episode.orbital import map_seed, orbital_map, terrain_view
from rover_sim.errors import UserError
from rover_sim.runs.options import RunConfig, run_options
from rover_sim.runs.run import Run, build_parts, load_terrain, sample_dict, start_run
from strategies.base import TerrainView

__all__ = [
    "ACTIONS",
    "MOVES",
    "OBSERVATION_KEYS",
    "REWARDS",
    "STRATEGY_OPTIONS",
    "ArraySpec",
    "ExploreTask",
    "StrategyPolicy",
]

#: How an action names where to go: "neighbour", one of the 8 lattice neighbours of the
#: rover's cell (`MOVES`); "cell", any cell of the lattice, by its index row * cols + col.
ACTIONS = ("neighbour", "cell")
#: The 8 neighbour moves in action order, as (d_row, d_col): north (+y) first, then
#: clockwise: N, NE, E, SE, S, SW, W, NW.
MOVES = ((1, 0), (1, 1), (0, 1), (-1, 1), (-1, 0), (-1, -1), (0, -1), (1, -1))
#: What the reward counts, before the cost terms:
#: "variance": the reduction of the model's mean predictive variance over the grid by the
#: step's sample (what a real rover can know); "rms": the reduction of the RMS error of
#: the model's mean against the true field (privileged: a simulator-only oracle reward).
REWARDS = ("variance", "rms")
#: The run options that describe a strategy: in an environment the agent is the strategy.
STRATEGY_OPTIONS = ("strategy", "horizon", "stride", "strategy_options")
#: Budget kinds in the ``budget_left`` vector, after the samples.
_BUDGET_ORDER = ("energy_j", "time_s", "distance_m")
#: The terrain layers, in ``terrain`` order (`strategies.base.TerrainView`'s fields).
TERRAIN_LAYERS = ("elevation_m", "slope_deg", "aspect_deg", "rough_slope_deg")


@dataclass(frozen=True)
class ArraySpec:
    """One observation entry: shape, dtype and bounds (inclusive; a scalar, or an array of
    the entry's shape), and what it means."""

    shape: tuple[int, ...]
    dtype: type
    low: float | np.ndarray
    high: float | np.ndarray
    help: str


#: The observation's entries, in order, with what each holds (``layout`` gives shapes).
OBSERVATION_KEYS = {
    "mean": "the model's predictive mean at each cell, in the field's units; 0 before the first fit and "
    "where the map has no data",
    "variance": "the model's predictive variance at each cell, field units squared; 0 before the first fit "
    "and where the map has no data",
    "sampled": "1 where a sample has been taken (the cell nearest each measurement)",
    "has_data": "1 where the cell is on the planning grid (the map has data there)",
    "rover_cell": "(row, col) of the cell nearest the rover",
    "terrain": "the orbital map on the lattice, layers elevation_m, slope_deg, aspect_deg, "
    "rough_slope_deg (`strategies.base.TerrainView`); 0 where the map has no data",
    "budget_left": "fraction left of: the sample count, then the energy, time and distance budgets "
    "(1 where there is no budget of that kind), each in [0, 1]",
    "fitted": "1 once the model has been fitted (after the seed samples), else 0",
}


def _lattice(terrain: Any) -> tuple[np.ndarray, float, tuple[int, int]]:
    """(the (2,) position of lattice cell (0, 0), the spacing, (rows, cols))."""
    cells = np.asarray(terrain.grid_cells)
    origin = terrain.grid_xy_m[0] - cells[0][::-1] * terrain.grid_spacing_m
    return origin, float(terrain.grid_spacing_m), tuple(int(n) for n in terrain.grid_shape)  # type: ignore[return-value]


class ExploreTask:
    """The exploration episode as an agent sees it (see the module's docstring).

    Args:
        action: `ACTIONS`; "neighbour" (default, the paper's movement constraint) or "cell".
        reward: `REWARDS`; "variance" (default) or "rms" (an oracle: it uses the true field).
        energy_weight_per_kj: subtracted from the reward per kJ of the step's battery
            energy (its leg's drive and hotel load, the measurement and the learner's
            computing; physics mode), 1/kJ.
        distance_weight_per_m: subtracted per metre the step drove (both modes), 1/m.
        out: a folder; each episode writes its run folder (``metrics.json``, ``run.mcap``
            and the rest, exactly as ``rover-sim run --out``) into ``out/episode-NNNN``,
            the next number no episode has taken (environments side by side share ``out``).
        overwrite: delete the episode folders ``out`` holds from before (without it, they
            are an error).
        **run_options: any `RunConfig` option of ``rover-sim run`` by its field name
            (``terrain="townsend"``, ``mode="grid"``, ``budget_energy_j=5e5``...), but
            those of a strategy (`STRATEGY_OPTIONS`), and ``seed``, which each reset sets.

    Raises:
        UserError (or another of `rover_sim.errors.USER_ERRORS`: a terrain's, a model's):
            an unknown or bad option, naming it and what is accepted.
    """

    def __init__(
        self,
        *,
        action: str = "neighbour",
        reward: str = "variance",
        energy_weight_per_kj: float = 0.0,
        distance_weight_per_m: float = 0.0,
        out: str | Path | None = None,
        overwrite: bool = False,
        **run_options: Any,
    ) -> None:
        if action not in ACTIONS:
            raise UserError(f"action {action!r} is not one of {', '.join(ACTIONS)}")
        if reward not in REWARDS:
            raise UserError(f"reward {reward!r} is not one of {', '.join(REWARDS)}")
        for name, weight in (("energy_weight_per_kj", energy_weight_per_kj),
                             ("distance_weight_per_m", distance_weight_per_m)):  # fmt: skip
            if not isinstance(weight, int | float) or isinstance(weight, bool) or not math.isfinite(weight):
                raise UserError(f"{name} must be a finite number, got {weight!r}")
            if weight < 0:
                raise UserError(f"{name} must be at least 0 (a cost), got {weight!r}")
        if not isinstance(overwrite, bool):
            raise UserError(f"overwrite must be True or False, got {overwrite!r}")
        accepted = [o.name for o in run_options_of_env()]
        for name in run_options:
            if name not in accepted:
                why = (
                    "the agent chooses the waypoints, so there is no strategy"
                    if name in STRATEGY_OPTIONS
                    else "each reset(seed=...) sets it"
                    if name == "seed"
                    else "not a run option"
                )
                raise UserError(
                    f"environment option {name!r} is not accepted ({why}); accepted: action, reward, "
                    f"energy_weight_per_kj, distance_weight_per_m, out, overwrite, {', '.join(accepted)}"
                )
        self.action, self.reward_kind = action, reward
        self.energy_weight_per_kj = float(energy_weight_per_kj)
        self.distance_weight_per_m = float(distance_weight_per_m)
        self.out = None if out is None else Path(out)
        self.config = RunConfig(**run_options, strategy="agent")
        self.config.validate()
        if self.config.mode != "physics" and energy_weight_per_kj != 0:
            raise UserError(
                f"energy_weight_per_kj={energy_weight_per_kj!r} applies in physics mode only: the grid "
                "rover spends no energy (distance_weight_per_m prices its moves)"
            )
        earlier: list[str] = []
        if self.out is not None and self.out.is_dir():
            earlier = sorted(p.name for p in self.out.glob("episode-*") if p.is_dir())
            if earlier and not overwrite:
                raise UserError(
                    f"{str(self.out)!r} already holds episodes ({', '.join(earlier[:3])}"
                    f"{', ...' if len(earlier) > 3 else ''}); pass overwrite=True or choose another out"
                )
        self.terrain = load_terrain(self.config)
        build_parts(self.config, self.terrain, with_strategy=False)  # bad names and options fail here
        # overwrite, once every option is known to be good: nothing of an earlier episode
        # may be mistaken for a new one.
        for name in earlier:
            shutil.rmtree(self.out / name)  # type: ignore[operator]
        self._origin_m, self._spacing_m, self.shape = _lattice(self.terrain)
        rows, cols = self.shape
        cells = np.asarray(self.terrain.grid_cells)
        self._cell_of = -np.ones(self.shape, dtype=np.int64)  # lattice -> grid cell index
        self._cell_of[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
        self._has_data = (self._cell_of >= 0).astype(np.int8)
        self.num_actions = len(MOVES) if action == "neighbour" else rows * cols
        self.run: Run | None = None
        self.episodes = 0
        # The map of seed 0: every episode's, unless the map has a height error, which each
        # episode's seed draws anew (`reset` takes the run's view).
        self._terrain_layers = self._terrain_arrays(
            terrain_view(self.terrain, orbital_map(self.terrain, self.config.resolved_map, seed=map_seed(0)))
        )
        # Each layer's range: the map's own heights (any, where its error is drawn per
        # episode); slopes in [0, 90] and aspect in [0, 360] degrees.
        layers = self._terrain_layers
        shape = layers.shape
        low = np.zeros(shape, dtype=np.float32)
        high = np.empty(shape, dtype=np.float32)
        low[0], high[0] = min(0.0, float(layers[0].min())), max(0.0, float(layers[0].max()))
        if self.config.resolved_map.noise_m:
            low[0], high[0] = -np.inf, np.inf
        high[1], high[2], high[3] = 90.0, 360.0, 90.0
        self._terrain_bounds = (low, high)

    # -- what the agent sees ----------------------------------------------------------

    @property
    def layout(self) -> dict[str, ArraySpec]:
        """Every observation entry's `ArraySpec`, in `OBSERVATION_KEYS` order."""
        rows, cols = self.shape
        grid = (rows, cols)
        inf = math.inf
        return {
            "mean": ArraySpec(grid, np.float32, -inf, inf, OBSERVATION_KEYS["mean"]),
            "variance": ArraySpec(grid, np.float32, 0.0, inf, OBSERVATION_KEYS["variance"]),
            "sampled": ArraySpec(grid, np.int8, 0, 1, OBSERVATION_KEYS["sampled"]),
            "has_data": ArraySpec(grid, np.int8, 0, 1, OBSERVATION_KEYS["has_data"]),
            "rover_cell": ArraySpec(
                (2,),
                np.int64,
                np.zeros(2, np.int64),
                np.array([rows - 1, cols - 1]),
                OBSERVATION_KEYS["rover_cell"],
            ),  # fmt: skip
            "terrain": ArraySpec(
                (len(TERRAIN_LAYERS), rows, cols),
                np.float32,
                *self._terrain_bounds,
                OBSERVATION_KEYS["terrain"],
            ),  # fmt: skip
            "budget_left": ArraySpec(
                (1 + len(_BUDGET_ORDER),), np.float32, 0.0, 1.0, OBSERVATION_KEYS["budget_left"]
            ),  # fmt: skip
            "fitted": ArraySpec((), np.int8, 0, 1, OBSERVATION_KEYS["fitted"]),
        }

    def _terrain_arrays(self, view: TerrainView) -> np.ndarray:
        """The view's layers (`TERRAIN_LAYERS`) on the lattice, (layers, rows, cols) float32."""
        layers = np.zeros((len(TERRAIN_LAYERS), *self.shape), dtype=np.float32)
        for k, name in enumerate(TERRAIN_LAYERS):
            layers[k] = self._on_lattice(np.nan_to_num(getattr(view, name), nan=0.0))
        return layers

    def _on_lattice(self, values: np.ndarray) -> np.ndarray:
        """(m,) values on the grid's cells as a (rows, cols) float32 array, 0 off the grid."""
        out = np.zeros(self.shape, dtype=np.float32)
        cells = np.asarray(self.terrain.grid_cells)
        out[cells[:, 0], cells[:, 1]] = values
        return out

    def _rover_cell(self) -> tuple[int, int]:
        """(row, col) of the grid cell nearest the rover."""
        episode = self._episode()
        row, col = np.asarray(self.terrain.grid_cells)[episode.grid.nearest(episode.position)]
        return int(row), int(col)

    def observe(self) -> dict[str, np.ndarray]:
        """The observation now (`OBSERVATION_KEYS`): also valid after the last step."""
        episode = self._episode()
        grid_cells = np.asarray(self.terrain.grid_cells)
        fitted = episode.mean is not None
        sampled = np.zeros(self.shape, dtype=np.int8)
        for sample in episode.samples:
            row, col = grid_cells[sample.cell]
            sampled[row, col] = 1
        left = episode.ledger.left()
        limits = episode.budget.as_dict()
        fractions = [1.0 - len(episode.samples) / episode.total]
        for key in _BUDGET_ORDER:
            limit = limits[key]
            fractions.append(1.0 if limit is None else float(np.clip(left[key] / limit, 0.0, 1.0)))
        return {
            "mean": self._on_lattice(episode.mean) if fitted else np.zeros(self.shape, np.float32),
            "variance": self._on_lattice(np.maximum(episode.variance, 0.0))
            if fitted
            else np.zeros(self.shape, np.float32),
            "sampled": sampled,
            "has_data": self._has_data.copy(),
            "rover_cell": np.array(self._rover_cell(), dtype=np.int64),
            "terrain": self._terrain_layers.copy(),
            "budget_left": np.asarray(fractions, dtype=np.float32),
            "fitted": np.array(int(fitted), dtype=np.int8),
        }

    def action_mask(self) -> np.ndarray:
        """(num_actions,) int8: 1 for an action whose target is a cell of the grid."""
        if self.action == "cell":
            return self._has_data.reshape(-1).copy()
        row, col = self._rover_cell()
        rows, cols = self.shape
        mask = np.zeros(len(MOVES), dtype=np.int8)
        for k, (d_row, d_col) in enumerate(MOVES):
            r, c = row + d_row, col + d_col
            mask[k] = 0 <= r < rows and 0 <= c < cols and bool(self._has_data[r, c])
        return mask

    # -- acting -----------------------------------------------------------------------

    def waypoint(self, action: int) -> tuple[np.ndarray, str | None]:
        """(the (2,) waypoint ``action`` names, metres; None, or why it cannot be used: a
        target off the lattice or in a cell the map has no data for). The loop replaces an
        unusable waypoint by the nearest unsampled cell and records why, as it does a
        strategy's (``rejected_waypoint`` in metrics.json)."""
        if self.action == "cell":
            row, col = divmod(int(action), self.shape[1])
        else:
            here_row, here_col = self._rover_cell()
            d_row, d_col = MOVES[int(action)]
            row, col = here_row + d_row, here_col + d_col
        rows, cols = self.shape
        on_lattice = 0 <= row < rows and 0 <= col < cols
        if on_lattice and self._cell_of[row, col] >= 0:
            return self.terrain.grid_xy_m[self._cell_of[row, col]].copy(), None  # the grid's own position
        where = self._origin_m + np.array([col, row], dtype=np.float64) * self._spacing_m
        if not on_lattice:
            return where, f"off the map (lattice row {row}, col {col})"
        return where, f"a cell the map has no data for (row {row}, col {col})"

    def action_of(self, waypoint_xy_m: np.ndarray) -> int:
        """The "cell" action nearest a waypoint (metres)."""
        col, row = np.rint((np.asarray(waypoint_xy_m, dtype=np.float64) - self._origin_m) / self._spacing_m)
        rows, cols = self.shape
        return int(np.clip(row, 0, rows - 1)) * cols + int(np.clip(col, 0, cols - 1))

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        """Start an episode with ``seed`` (as ``rover-sim run --seed``); returns the observation.
        An unfinished episode is closed first (its log stays readable; no metrics.json)."""
        self.close()
        self.run = None  # a reset that fails leaves no episode to step
        config = dataclasses.replace(self.config, seed=int(seed))
        out = None if self.out is None else self._claim_folder()
        options = {
            "action": self.action,
            "reward": self.reward_kind,
            "energy_weight_per_kj": self.energy_weight_per_kj,
            "distance_weight_per_m": self.distance_weight_per_m,
        }
        self.run = start_run(config, out, terrain=self.terrain, with_strategy=False,
                             strategy_options=options)  # fmt: skip
        self._terrain_layers = self._terrain_arrays(self.run.map_view)
        return self.observe()

    def step(self, action: int) -> tuple[dict[str, np.ndarray], float, bool, dict[str, Any]]:
        """Take ``action``: drive, measure, fit. Returns (observation, reward, terminated, info).

        ``info`` holds the sample (its ``sample`` record as metrics.json writes it, less the
        leg's wall-clock ``wall_s``), the
        step's ``energy_j`` and ``distance_m``, ``action_mask`` for the next step,
        ``ended_by`` and, once terminated, the run's whole metrics document (``metrics``).
        ``rms`` is there for evaluation: it is computed against the true field, which
        the agent must not learn from unless it means to (reward "rms").

        Raises:
            RuntimeError: no episode running (call reset first) or it is over.
            ValueError: ``action`` is not an integer in [0, num_actions).
        """
        episode = self._episode()
        if episode.observation is None:
            raise RuntimeError(f"the episode is over (ended by {episode.ended_by}); call reset()")
        given = np.asarray(action) if isinstance(action, np.ndarray | np.generic) else action
        integral = isinstance(given, int | np.integer) or (
            isinstance(given, np.ndarray) and given.shape == () and np.issubdtype(given.dtype, np.integer)
        )
        if isinstance(given, bool | np.bool_) or not integral or not 0 <= int(given) < self.num_actions:
            raise ValueError(f"action must be an integer in [0, {self.num_actions}), got {action!r}")
        before = self._score(episode)
        waypoint, unusable = self.waypoint(int(given))
        sample = episode.step(waypoint, unusable=unusable)
        return self._after(sample, before)

    def _after(
        self, sample: Any, before: float | None
    ) -> tuple[dict[str, np.ndarray], float, bool, dict[str, Any]]:
        episode = self._episode()
        after = self._score(episode)
        gain = 0.0 if before is None or after is None else before - after
        energy_j = 0.0 if sample.cost is None else float(sum(sample.cost[t] for t in ENERGY_TERMS))
        distance_m = float(episode.legs[-1].distance_m)  # this step's (the ledger's is cumulative)
        reward = (
            gain - self.energy_weight_per_kj * energy_j / 1000.0 - self.distance_weight_per_m * distance_m
        )
        terminated = episode.observation is None
        record = sample_dict(sample)
        if "leg" in record:  # the wall-clock time it took, which no seed repeats
            record["leg"] = {k: v for k, v in record["leg"].items() if k != "wall_s"}
        info: dict[str, Any] = {
            "sample": record,
            "energy_j": energy_j,
            "distance_m": distance_m,
            "rms": episode.rms[-1],
            "mean_variance": episode.mean_variance[-1],
            "ended_by": episode.ended_by if terminated else None,
            "action_mask": self.action_mask(),
        }
        if terminated:
            info["metrics"] = self._run().finish()
        return self.observe(), float(reward), terminated, info

    def _claim_folder(self) -> Path:
        """The next ``out/episode-NNNN`` no episode has taken, made here: making a folder
        is atomic, so environments side by side (``make_vec``) never share one."""
        assert self.out is not None
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise UserError(f"cannot write to {str(self.out)!r}: {error.strerror or error}") from error
        while True:
            folder = self.out / f"episode-{self.episodes:04d}"
            self.episodes += 1
            try:
                folder.mkdir()
                return folder
            except FileExistsError:
                continue

    def _score(self, episode: Any) -> float | None:
        """What the reward's first term reduces: mean variance, or RMS error (oracle)."""
        series = episode.mean_variance if self.reward_kind == "variance" else episode.rms
        return series[-1] if series else None

    # -- plumbing ---------------------------------------------------------------------

    def _run(self) -> Run:
        if self.run is None:
            raise RuntimeError("no episode: call reset() first")
        return self.run

    def _episode(self) -> Any:
        return self._run().episode

    def close(self) -> None:
        """Close the running episode's log and video (what was written stays readable)."""
        if self.run is not None:
            self.run.close()

    def render_rgb(self, scale_px: int = 12) -> np.ndarray:
        """(H, W, 3) uint8: the model's mean (left) and variance (right) on the lattice,
        north up, sampled cells dark, the rover's cell white."""
        from matplotlib import colormaps

        observation = self.observe()
        panels = []
        for key in ("mean", "variance"):
            values = observation[key].astype(np.float64)
            known = observation["has_data"] == 1
            span = np.ptp(values[known]) if known.any() else 0.0
            scaled = (values - values[known].min()) / span if span > 0 else np.zeros_like(values)
            rgb = colormaps["viridis"](scaled)[..., :3]
            rgb[~known] = 0.5
            rgb[observation["sampled"] == 1] *= 0.35
            row, col = observation["rover_cell"]
            rgb[row, col] = 1.0
            panels.append(np.flipud(rgb))  # row 0 is south: north up on screen
        gap = np.ones((self.shape[0], 1, 3))
        image = np.concatenate([panels[0], gap, panels[1]], axis=1)
        image = np.repeat(np.repeat(image, scale_px, axis=0), scale_px, axis=1)
        return (image * 255).round().astype(np.uint8)


def run_options_of_env() -> tuple[Any, ...]:
    """The `RunConfig` options an environment takes (all but a strategy's and the seed)."""
    return tuple(o for o in run_options() if o.name not in (*STRATEGY_OPTIONS, "seed"))


class StrategyPolicy:
    """A strategy plugin driving an environment: it is reset with the episode's grid,
    start and generator (as ``rover-sim run`` resets it), and each proposal becomes the
    "cell" action of its cell, which goes to the cell's own position; so for a strategy
    that proposes cells (the built-in ones do), the episode is the one ``rover-sim run
    --strategy NAME`` drives with the same seed.

    Example::

        task = env.unwrapped.task  # an environment made with action="cell"
        policy = StrategyPolicy(make_strategy("active", horizon="nn"))
        observation, info = env.reset(seed=3)
        policy.reset(task)
        terminated = False
        while not terminated:
            observation, reward, terminated, truncated, info = env.step(policy.action(task))
    """

    def __init__(self, strategy: Any) -> None:
        self.strategy = strategy

    def reset(self, task: ExploreTask) -> None:
        """Reset the strategy for ``task``'s current episode."""
        task._episode().reset_strategy(self.strategy)

    def propose(self, task: ExploreTask) -> np.ndarray:
        """The strategy's waypoint for ``task``'s next step, metres."""
        observation = task._episode().observation
        if observation is None:
            raise RuntimeError("the episode is over; call reset()")
        return self.strategy.propose(observation)

    def action(self, task: ExploreTask) -> int:
        """The "cell" action nearest the strategy's waypoint (exact where it proposes cells)."""
        return task.action_of(self.propose(task))
