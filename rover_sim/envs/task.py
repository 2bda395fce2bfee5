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
import sys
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
    "DEFAULT_ENV_SAMPLES",
    "MOVES",
    "OBSERVATION_KEYS",
    "REWARDS",
    "SEEDS_BY",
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
#: What the reward counts, before the cost terms. Each is a score that starts at 1 before
#: any sample and that the step's sample lowers; the reward is the drop, so an episode's
#: return is the score left by the seed samples less the final score, whatever came
#: between, and no return is raised but by a lower final score.
#: "variance": the model's integrated variance over the grid (the mean over its cells) as
#: a fraction of its prior variance (`prior_variance`): what a real rover can know;
#: "rms": the RMS error of the model's mean against the true field, as a fraction of the
#: field's own standard deviation over the grid (privileged: a simulator-only oracle).
REWARDS = ("variance", "rms")
#: Who places the samples before the first fit: "environment", the paper's learner's
#: random walk over unsampled neighbours from the start cell (from the episode's seed,
#: as `rover-sim run --strategy active` takes them), inside `reset`; "agent", the agent's
#: first actions.
SEEDS_BY = ("environment", "agent")
#: The environment's sample count when none is given: enough for a policy to show what
#: it learned, few enough that every policy has not yet converged.
DEFAULT_ENV_SAMPLES = 60
#: `ExploreTask`'s own options (every other is a run option).
TASK_OPTIONS = ("action", "reward", "seeds_by", "mask_sampled", "flatten", "world_option", "energy_weight_per_kj",
                "distance_weight_per_m", "energy_weight_per_budget", "distance_weight_per_budget", "out",
                "overwrite")  # fmt: skip
#: The clip of the standardised mean (`OBSERVATION_KEYS`), in standard deviations.
MEAN_CLIP = 10.0
#: The run options that describe a strategy: in an environment the agent is the strategy.
STRATEGY_OPTIONS = ("strategy", "horizon", "stride", "strategy_options")
#: Budget kinds in the ``budget_left`` vector, after the samples.
_BUDGET_ORDER = ("energy_j", "time_s", "distance_m")
#: The orbital map's entries of the observation, each a (rows, cols) layer.
TERRAIN_KEYS = ("elevation", "slope", "aspect_east", "aspect_north", "roughness")


@dataclass(frozen=True)
class ArraySpec:
    """One observation entry: shape, dtype and bounds (inclusive; a scalar, or an array of
    the entry's shape), and what it means."""

    shape: tuple[int, ...]
    dtype: type
    low: float | np.ndarray
    high: float | np.ndarray
    help: str


#: The observation's entries, in order, with what each holds (``layout`` gives shapes and
#: bounds). Every entry is a float32 Box with finite bounds, (rows, cols) but the last two,
#: so that learning libraries take the dict as it is (Stable-Baselines3's check_env passes).
OBSERVATION_KEYS = {
    "mean": "the model's predictive mean at each cell, standardised by the values measured so far "
    "((mean - their mean) / their standard deviation; 1 for a deviation of 0), clipped to [-10, 10]; "
    "0 before the first fit and where the map has no data",
    "variance": "the model's predictive variance at each cell as a fraction of its prior variance, "
    "clipped to [0, 1]; 1 before the first fit, 0 where the map has no data",
    "sampled": "1 where a sample has been taken (the cell nearest each measurement)",
    "has_data": "1 where the cell is on the planning grid (the map has data there)",
    "rover": "1 at the cell nearest the rover, else 0",
    "elevation": "the orbital map's height less its mean over the grid, over half its range there "
    "(so in [-1, 1]); 0 where the map has no data",
    "slope": "the orbital map's slope over 90 degrees (so in [0, 1])",
    "aspect_east": "the sine of the orbital map's aspect (the compass direction the slope faces "
    "downhill): 1 facing east; 0 where level or without data",
    "aspect_north": "the cosine of the orbital map's aspect: 1 facing north; 0 where level or without data",
    "roughness": "the orbital map's roughness (`TerrainView.rough_slope_deg`) over 90 degrees",
    "budget_left": "fraction left of: the sample count, then the energy, time and distance budgets "
    "(1 where there is no budget of that kind), each in [0, 1]",
    "fitted": "(1,): 1 once the model has been fitted (after the seed samples), else 0",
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
        seeds_by: `SEEDS_BY`; "environment" (default: `reset` takes the seed samples) or
            "agent".
        mask_sampled: whether `action_mask` leaves out cells already sampled (default
            True; a neighbour move where every neighbour is sampled allows them all).
        flatten: give each (rows, cols) entry as a (rows * cols,) vector, row by row
            (default False: 2-D layers, which keep the lattice for a convolutional
            policy; Stable-Baselines3's checker advises flat vectors for its MLP policies).
        world_option: the terrain option each reset sets to the episode's seed, so each
            episode explores a new world: "auto" (default) is ``field_seed`` where the
            terrain takes it (``random-field``) and none elsewhere; "seed" for the lunar
            swaths' generator; None keeps one world. An option given in
            ``terrain_options`` is never overridden.
        energy_weight_per_kj: subtracted from the reward per kJ of the step's battery
            energy (its leg's drive and hotel load, the measurement and the learner's
            computing; physics mode), 1/kJ.
        distance_weight_per_m: subtracted per metre the step drove (both modes), 1/m.
        energy_weight_per_budget: subtracted per whole energy budget the step spent
            (its energy over ``budget_energy_j``, which it needs): a cost whose scale is
            the same for every rover.
        distance_weight_per_budget: subtracted per whole distance budget the step drove
            (over ``budget_distance_m``, which it needs).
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
        seeds_by: str = "environment",
        mask_sampled: bool = True,
        flatten: bool = False,
        world_option: str | None = "auto",
        energy_weight_per_kj: float = 0.0,
        distance_weight_per_m: float = 0.0,
        energy_weight_per_budget: float = 0.0,
        distance_weight_per_budget: float = 0.0,
        out: str | Path | None = None,
        overwrite: bool = False,
        **run_options: Any,
    ) -> None:
        if action not in ACTIONS:
            raise UserError(f"action {action!r} is not one of {', '.join(ACTIONS)}")
        if reward not in REWARDS:
            raise UserError(f"reward {reward!r} is not one of {', '.join(REWARDS)}")
        if seeds_by not in SEEDS_BY:
            raise UserError(f"seeds_by {seeds_by!r} is not one of {', '.join(SEEDS_BY)}")
        for name, flag in (("mask_sampled", mask_sampled), ("flatten", flatten)):
            if not isinstance(flag, bool):
                raise UserError(f"{name} must be True or False, got {flag!r}")
        if world_option is not None and not isinstance(world_option, str):
            raise UserError(
                f"world_option must be a terrain option's name, 'auto' or None, got {world_option!r}"
            )
        weights = {"energy_weight_per_kj": energy_weight_per_kj, "distance_weight_per_m": distance_weight_per_m,
                   "energy_weight_per_budget": energy_weight_per_budget,
                   "distance_weight_per_budget": distance_weight_per_budget}  # fmt: skip
        for name, weight in weights.items():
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
                    f"environment option {name!r} is not accepted ({why}); accepted: {', '.join(TASK_OPTIONS)}, "
                    f"{', '.join(accepted)}"
                )
        self.action, self.reward_kind, self.seeds_by = action, reward, seeds_by
        self.mask_sampled, self.flatten = mask_sampled, flatten
        self.weights = {name: float(weight) for name, weight in weights.items()}
        self.out = None if out is None else Path(out)
        if "samples" not in run_options:
            run_options["samples"] = DEFAULT_ENV_SAMPLES
            self._default_samples = True
        else:
            self._default_samples = False
        self.config = RunConfig(**run_options, strategy="agent")
        self.config.validate()
        if self.config.mode != "physics" and (energy_weight_per_kj != 0 or energy_weight_per_budget != 0):
            raise UserError(
                "energy_weight_per_kj and energy_weight_per_budget apply in physics mode only: the grid "
                "rover spends no energy (distance_weight_per_m prices its moves)"
            )
        for name, budget in (("energy_weight_per_budget", "budget_energy_j"),
                             ("distance_weight_per_budget", "budget_distance_m")):  # fmt: skip
            if weights[name] != 0 and getattr(self.config, budget) is None:
                raise UserError(f"{name} prices a share of the budget: give {budget} too")
        earlier: list[str] = []
        if self.out is not None and self.out.is_dir():
            earlier = sorted(p.name for p in self.out.glob("episode-*") if p.is_dir())
            if earlier and not overwrite:
                raise UserError(
                    f"{str(self.out)!r} already holds episodes ({', '.join(earlier[:3])}"
                    f"{', ...' if len(earlier) > 3 else ''}); pass overwrite=True or choose another out"
                )
        self.world_option = self._world_option(world_option)
        self.terrain = load_terrain(self._world_config(0))
        if self._default_samples:  # a small terrain: every cell
            self.config = dataclasses.replace(
                self.config, samples=min(DEFAULT_ENV_SAMPLES, self.terrain.num_cells)
            )
        # Bad names and options fail here.
        build_parts(self._world_config(0), self.terrain, with_strategy=False)
        # overwrite, once every option is known to be good: nothing of an earlier episode
        # may be mistaken for a new one.
        for name in earlier:
            shutil.rmtree(self.out / name)  # type: ignore[operator]
        self.shape = _lattice(self.terrain)[2]
        rows, cols = self.shape
        self._adopt(self.terrain)
        self.num_actions = len(MOVES) if action == "neighbour" else rows * cols
        self.run: Run | None = None
        self.episodes = 0
        # The map of seed 0 until the first reset takes its episode's (`reset`).
        self._terrain_layers = self._terrain_arrays(
            terrain_view(self.terrain, orbital_map(self.terrain, self.config.resolved_map, seed=map_seed(0)))
        )
        self._score_now = 1.0
        self._variance_reference: float | None = None
        self._live = self._live_server()

    def _live_server(self) -> Any:
        """One live server for every episode (``live``), started once the options are good."""
        if self.config.live is None:
            return None
        if self.out is None:
            raise UserError(
                "live serves each episode's log as it is written, so it needs the log: give the environment an out folder"
            )
        from rover_sim.records.live import LiveAddress, LiveServer
        from rover_sim.records.recorder import advertise_log_topics

        server = LiveServer(LiveAddress.parse(self.config.live), name="rover-sim environment")
        advertise_log_topics(server)  # a client can subscribe before the first reset
        print(f"rover-sim: serving the episodes live on {server.url}", file=sys.stderr)
        return server

    def _adopt(self, terrain: Any) -> None:
        """Make ``terrain`` the world the actions and the observation refer to: its
        lattice's origin and spacing, the grid cell of each lattice cell, and where the map
        has data."""
        self.terrain = terrain
        self._origin_m, self._spacing_m, _ = _lattice(terrain)
        cells = np.asarray(terrain.grid_cells)
        self._cell_of = -np.ones(self.shape, dtype=np.int64)  # lattice -> grid cell index
        self._cell_of[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
        self._has_data = (self._cell_of >= 0).astype(np.int8)

    def _sampled(self) -> np.ndarray:
        """(rows, cols) bool: the lattice cells a sample has been taken in (the cell
        nearest each measurement)."""
        sampled = np.zeros(self.shape, dtype=bool)
        cells = np.asarray(self.terrain.grid_cells)[[s.cell for s in self._episode().samples]]
        sampled[cells[:, 0], cells[:, 1]] = True
        return sampled

    def _world_option(self, option: str | None) -> str | None:
        """The terrain option each reset sets to its seed, checked (`world_option`)."""
        from rover_sim.registry import accepted_options, resolve

        if option is None or self.config.dem:
            if option not in (None, "auto"):
                raise UserError(
                    f"world_option={option!r}: a GeoTIFF terrain has no option that draws a new world"
                )
            return None
        accepted = accepted_options(resolve(self.config.terrain, "terrain")) or set()
        if option == "auto":
            option = "field_seed" if "field_seed" in accepted else None
        elif option not in accepted:
            raise UserError(
                f"world_option={option!r} is not an option of the terrain {self.config.terrain!r}; "
                f"its options: {', '.join(sorted(accepted)) or 'none'}"
            )
        if option is not None and option in self.config.terrain_options:
            return None  # given: one world, the one asked for
        return option

    def _world_config(self, seed: int) -> RunConfig:
        """The run configuration of an episode of ``seed``: its world drawn from it
        (`world_option`) and the seed itself."""
        config = dataclasses.replace(self.config, seed=int(seed))
        if self.world_option is None:
            return config
        return dataclasses.replace(
            config, terrain_options={**config.terrain_options, self.world_option: int(seed)}
        )

    # -- what the agent sees ----------------------------------------------------------

    @property
    def layout(self) -> dict[str, ArraySpec]:
        """Every observation entry's `ArraySpec`, in `OBSERVATION_KEYS` order."""
        grid = (self.shape[0] * self.shape[1],) if self.flatten else self.shape
        bounds = {"mean": (-MEAN_CLIP, MEAN_CLIP), "elevation": (-1.0, 1.0), "aspect_east": (-1.0, 1.0),
                  "aspect_north": (-1.0, 1.0)}  # fmt: skip
        shapes = {"budget_left": (1 + len(_BUDGET_ORDER),), "fitted": (1,)}
        return {
            key: ArraySpec(shapes.get(key, grid), np.float32, *bounds.get(key, (0.0, 1.0)), meaning)
            for key, meaning in OBSERVATION_KEYS.items()
        }

    def _terrain_arrays(self, view: TerrainView) -> dict[str, np.ndarray]:
        """The view's entries (`TERRAIN_KEYS`) on the lattice, each (rows, cols) float32."""
        height = np.asarray(view.elevation_m, dtype=np.float64)
        known = np.isfinite(height)
        relative = np.zeros_like(height)
        if known.any():
            centred = height[known] - height[known].mean()
            half_range = float(np.max(np.abs(centred)))
            relative[known] = centred / half_range if half_range > 0 else 0.0
        aspect = np.radians(np.nan_to_num(np.asarray(view.aspect_deg, dtype=np.float64), nan=0.0))
        slope = np.nan_to_num(np.asarray(view.slope_deg, dtype=np.float64), nan=0.0)
        level = slope <= 0.0
        values = {
            "elevation": relative,
            "slope": np.clip(slope / 90.0, 0.0, 1.0),
            "aspect_east": np.where(level, 0.0, np.sin(aspect)),
            "aspect_north": np.where(level, 0.0, np.cos(aspect)),
            "roughness": np.clip(np.nan_to_num(view.rough_slope_deg, nan=0.0) / 90.0, 0.0, 1.0),
        }
        return {key: self._on_lattice(values[key]) for key in TERRAIN_KEYS}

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
        fitted = episode.mean is not None
        sampled = self._sampled().astype(np.float32)
        rover = np.zeros(self.shape, dtype=np.float32)
        rover[self._rover_cell()] = 1.0
        left = episode.ledger.left()
        limits = episode.budget.as_dict()
        fractions = [1.0 - len(episode.samples) / episode.total]
        for key in _BUDGET_ORDER:
            limit = limits[key]
            fractions.append(1.0 if limit is None else float(np.clip(left[key] / limit, 0.0, 1.0)))
        if fitted:
            values = np.array([s.value for s in episode.samples])
            spread = float(np.std(values))
            mean = self._on_lattice(np.clip((episode.mean - values.mean()) / (spread if spread > 0 else 1.0),
                                            -MEAN_CLIP, MEAN_CLIP))  # fmt: skip
            variance = self._on_lattice(self._variance_fraction(episode))
        else:
            mean = np.zeros(self.shape, np.float32)
            variance = self._has_data.astype(np.float32)
        observation = {
            "mean": mean,
            "variance": variance,
            "sampled": sampled,
            "has_data": self._has_data.astype(np.float32),
            "rover": rover,
            **{key: layer.copy() for key, layer in self._terrain_layers.items()},
            "budget_left": np.asarray(fractions, dtype=np.float32),
            "fitted": np.array([float(fitted)], dtype=np.float32),
        }
        if self.flatten:
            return {key: value.reshape(-1) for key, value in observation.items()}
        return observation

    def _variance_fraction(self, episode: Any) -> np.ndarray:
        """(m,) the model's variance at each cell as a fraction of its prior variance
        (`rover_sim.models.base.Model.prior_variance`; for a model without one, the
        variance of the values measured at the first fit, fixed for the episode), in
        [0, 1]."""
        reference = (
            episode.model.prior_variance()
            if callable(getattr(episode.model, "prior_variance", None))
            else None
        )
        if reference is None or not (math.isfinite(reference) and reference > 0):
            if self._variance_reference is None:
                measured = float(np.var([s.value for s in episode.samples]))
                self._variance_reference = measured if measured > 0 else 1.0
            reference = self._variance_reference
        return np.clip(np.maximum(episode.variance, 0.0) / reference, 0.0, 1.0)

    def action_mask(self) -> np.ndarray:
        """(num_actions,) int8: 1 for an action whose target is a cell of the grid, and (with
        ``mask_sampled``) one not sampled yet; a neighbour move where every neighbour on the
        grid is sampled allows them all (the rover crosses sampled ground to new cells)."""
        usable = self._has_data.astype(bool)
        if self.mask_sampled and self.run is not None:
            usable &= ~self._sampled()
        if self.action == "cell":
            return usable.reshape(-1).astype(np.int8)
        row, col = self._rover_cell() if self.run is not None else (-1, -1)
        rows, cols = self.shape
        on_grid = np.zeros(len(MOVES), dtype=bool)
        unsampled = np.zeros(len(MOVES), dtype=bool)
        for k, (d_row, d_col) in enumerate(MOVES):
            r, c = row + d_row, col + d_col
            if 0 <= r < rows and 0 <= c < cols:
                on_grid[k], unsampled[k] = bool(self._has_data[r, c]), bool(usable[r, c])
        return (unsampled if unsampled.any() else on_grid).astype(np.int8)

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
        """Start an episode with ``seed`` (as ``rover-sim run --seed``; with `world_option`,
        its world too) and take its seed samples (``seeds_by="environment"``); returns
        the observation. An unfinished episode is closed first (its log stays readable;
        no metrics.json).

        Raises:
            UserError: the world of this seed has another lattice than the first one's,
                or a budget ends before the seed samples are taken.
        """
        self._close_episode()
        self.run = None  # a reset that fails leaves no episode to step
        config = self._world_config(seed)
        terrain = self.terrain if self.world_option is None else load_terrain(config)
        if tuple(terrain.grid_shape) != self.shape:
            raise UserError(
                f"the world of seed {seed} has a {terrain.grid_shape} lattice, not {self.shape}: "
                "every episode's must match the spaces"
            )
        if terrain is not self.terrain:
            self._adopt(terrain)
        out = None if self.out is None else self._claim_folder()
        options = {"action": self.action, "reward": self.reward_kind, "seeds_by": self.seeds_by,
                   **{name: weight for name, weight in self.weights.items() if weight}}  # fmt: skip
        if self._live is not None and self.episodes > 1:  # (this episode has claimed its folder)
            self._live.restart_session()  # the clients' timeline starts again with the episode
        self.run = start_run(config, out, terrain=terrain, with_strategy=False,
                             strategy_options=options, live=self._live)  # fmt: skip
        self._terrain_layers = self._terrain_arrays(self.run.map_view)
        self._variance_reference = None
        self._score_now = 1.0
        self.seed_records: list[dict[str, Any]] = []
        if self.seeds_by == "environment":
            self._take_seed_samples()
        return self.observe()

    def _take_seed_samples(self) -> None:
        """The samples before the first fit, as the paper's learner takes them (a random
        walk over unsampled neighbours from the start, from the episode's seed)."""
        from rover_sim.registry import make_strategy

        episode = self._episode()
        walker = make_strategy("active", horizon="nn")
        episode.reset_strategy(walker)
        while episode.mean is None:
            if episode.observation is None:
                raise UserError(
                    f"the episode ended ({episode.ended_by}) before its {episode.seed_samples} seed samples: "
                    "give a larger budget or fewer seed_samples"
                )
            sample = episode.step(walker.propose(episode.observation))
            self.seed_records.append(self._record(sample))
        self._score_now = self._score(episode)

    @staticmethod
    def _record(sample: Any) -> dict[str, Any]:
        record = sample_dict(sample)
        if "leg" in record:  # the wall-clock time it took, which no seed repeats
            record["leg"] = {k: v for k, v in record["leg"].items() if k != "wall_s"}
        return record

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
        waypoint, unusable = self.waypoint(int(given))
        sample = episode.step(waypoint, unusable=unusable)
        return self._after(sample)

    def _after(self, sample: Any) -> tuple[dict[str, np.ndarray], float, bool, dict[str, Any]]:
        episode = self._episode()
        before, after = self._score_now, self._score(episode)
        self._score_now = after
        energy_j = 0.0 if sample.cost is None else float(sum(sample.cost[t] for t in ENERGY_TERMS))
        distance_m = float(episode.legs[-1].distance_m)  # this step's (the ledger's is cumulative)
        weights, config = self.weights, self.config
        cost = (
            weights["energy_weight_per_kj"] * energy_j / 1000.0
            + weights["distance_weight_per_m"] * distance_m
        )
        if weights["energy_weight_per_budget"]:
            cost += weights["energy_weight_per_budget"] * energy_j / float(config.budget_energy_j)  # type: ignore[arg-type]
        if weights["distance_weight_per_budget"]:
            cost += weights["distance_weight_per_budget"] * distance_m / float(config.budget_distance_m)  # type: ignore[arg-type]
        reward = (before - after) - cost
        terminated = episode.observation is None
        info: dict[str, Any] = {
            "sample": self._record(sample),
            "energy_j": energy_j,
            "distance_m": distance_m,
            "rms": episode.rms[-1],
            "mean_variance": episode.mean_variance[-1],
            "score": after,
            "rover_cell": self._rover_cell(),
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

    def _score(self, episode: Any) -> float:
        """What the reward's first term lowers (`REWARDS`): 1 before the first fit; then
        the integrated variance as a fraction of the prior's, or the RMS error as a
        fraction of the field's standard deviation over the grid (oracle)."""
        if episode.mean is None:
            return 1.0
        if self.reward_kind == "variance":
            return float(np.mean(self._variance_fraction(episode)))
        spread = float(np.std(self.terrain.truth))
        return float(episode.rms[-1]) / spread if spread > 0 else 0.0

    # -- plumbing ---------------------------------------------------------------------

    def _run(self) -> Run:
        if self.run is None:
            raise RuntimeError("no episode: call reset() first")
        return self.run

    def _episode(self) -> Any:
        return self._run().episode

    def _close_episode(self) -> None:
        """Close the running episode's log and video (what was written stays readable)."""
        if self.run is not None:
            self.run.close()

    def close(self) -> None:
        """Close the running episode's log and video (what was written stays readable), and
        stop the live server."""
        self._close_episode()
        if self._live is not None:
            self._live.close()

    def render_rgb(self, scale_px: int = 12) -> np.ndarray:
        """(H, W, 3) uint8: the model's mean (left) and variance (right) on the lattice,
        north up, sampled cells dark, the rover's cell white."""
        from matplotlib import colormaps

        observation = {key: value.reshape(self.shape) for key, value in self.observe().items()
                       if key in ("mean", "variance", "has_data", "sampled")}  # fmt: skip
        panels = []
        for key in ("mean", "variance"):
            values = observation[key].astype(np.float64)
            known = observation["has_data"] == 1.0
            span = np.ptp(values[known]) if known.any() else 0.0
            scaled = (values - values[known].min()) / span if span > 0 else np.zeros_like(values)
            rgb = colormaps["viridis"](scaled)[..., :3]
            rgb[~known] = 0.5
            rgb[observation["sampled"] == 1.0] *= 0.35
            row, col = self._rover_cell()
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
