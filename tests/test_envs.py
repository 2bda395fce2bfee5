"""The Gymnasium and dm_env environments: their own checkers, seeding, and that they step
the episode `rover-sim run` runs (same samples with the paper's learner, same files)."""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import gymnasium  # the rl extra's, in the test extra too: a missing one fails, not skips
import numpy as np
import pytest
from absl.testing import absltest
from dm_env import test_utils
from gymnasium.utils.env_checker import check_env

from rover_sim.envs.dm import ExploreEnvironment
from rover_sim.envs.gym import ENV_ID, ExploreEnv
from rover_sim.envs.task import MOVES, StrategyPolicy
from rover_sim.errors import UserError
from rover_sim.registry import make_strategy
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute

GRID = {"mode": "grid", "terrain": "parabola", "samples": 12, "seed_samples": 3}
#: A short drive: the parabola shrunk to a quarter, a few legs.
PHYSICS = {"terrain": "parabola", "world_scale": 0.25, "samples": 6, "seed_samples": 3, "render": False}
#: Keys that measure the machine, or say what chose the waypoints.
VOLATILE = {"wall_seconds", "fit_seconds", "predict_seconds", "wall_s", "strategy", "strategy_options"}


def _checked(**options) -> ExploreEnv:  # type: ignore[no-untyped-def]
    """Gymnasium's check_env on the registered environment, every warning of Gymnasium's
    an error."""
    import rover_sim  # noqa: F401  (registers the id)

    env = gymnasium.make(ENV_ID, disable_env_checker=True, **options).unwrapped
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    problems = [str(w.message) for w in caught if "WARN" in str(w.message)]
    assert not problems, problems
    return env


def test_gymnasium_check_env_grid() -> None:
    _checked(**GRID)


def test_gymnasium_check_env_cell_actions_and_rendering() -> None:
    env = _checked(**GRID, action="cell", render_mode="rgb_array")
    env.reset(seed=0)
    for action in (0, 22, 44, 66, 88):  # cells past the three seed samples: a fitted model
        env.step(action)
    image = env.render()
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3
    assert len(np.unique(image.reshape(-1, 3), axis=0)) > 3


#: check_env on a physics environment, in a process of its own: with no render mode given,
#: check_env makes one environment per declared mode, "human" (the live viewer) included,
#: whose window needs a display.
_CHECK_PHYSICS = f"""
import warnings, gymnasium, rover_sim
from gymnasium.utils.env_checker import check_env
env = gymnasium.make("rover_sim/Explore-v0", disable_env_checker=True, **{PHYSICS!r}).unwrapped
assert env.metadata["render_modes"] == ["rgb_array", "human"], env.metadata
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    check_env(env)
problems = [str(w.message) for w in caught if "WARN" in str(w.message)]
assert not problems, problems
print("checked")
"""


@pytest.mark.slow
def test_gymnasium_check_env_physics_with_every_render_mode(x_server) -> None:
    import os
    import subprocess
    import sys

    environment = {**os.environ, "DISPLAY": x_server, "LP_NUM_THREADS": "1"}
    environment.pop("WAYLAND_DISPLAY", None)
    result = subprocess.run([sys.executable, "-c", _CHECK_PHYSICS], capture_output=True, text=True,
                            env=environment, timeout=600)  # fmt: skip
    assert result.returncode == 0 and "checked" in result.stdout, result.stderr[-3000:]


def test_registered_under_its_id() -> None:
    import rover_sim  # noqa: F401  (registers the id)

    env = gymnasium.make(ENV_ID, **GRID)
    observation, info = env.reset(seed=4)
    assert env.observation_space.contains(observation)
    assert env.spec.id == "rover_sim/Explore-v0"
    assert isinstance(env.unwrapped, ExploreEnv)
    env.close()


class DmEnvironmentTest(test_utils.EnvironmentTestMixin, absltest.TestCase):
    """dm_env's own test mixin; a grid episode of 12 samples ends within its 20 steps."""

    def make_object_under_test(self):  # type: ignore[no-untyped-def]
        return ExploreEnvironment(seed=2, **GRID)


def _rollout(env, seed: int, steps: int) -> list:  # type: ignore[no-untyped-def]
    observation, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [observation]
    for _ in range(steps):
        observation, reward, terminated, _, info = env.step(env.action_space.sample())
        trace.append((observation, reward, info["sample"]))
        if terminated:
            break
    return trace


def _same(a, b) -> bool:  # type: ignore[no-untyped-def]
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and np.array_equal(a, b)
    return a == b


def test_reset_seed_semantics() -> None:
    """A seed gives the same episode; reset() without one draws the next seed from the
    generator the seeded reset made, so a sequence of episodes repeats too."""
    env, other = ExploreEnv(**GRID), ExploreEnv(**GRID)
    assert _same(_rollout(env, 7, 12), _rollout(other, 7, 12))
    assert not _same(_rollout(env, 7, 12), _rollout(env, 8, 12))
    env.reset(seed=5)
    other.reset(seed=5)
    seeds = [env.reset()[1]["seed"] for _ in range(3)]
    assert seeds == [other.reset()[1]["seed"] for _ in range(3)]
    assert len(set(seeds)) == 3


def _without(value, keys=VOLATILE):  # type: ignore[no-untyped-def]
    if isinstance(value, dict):
        return {k: _without(v, keys) for k, v in value.items() if k not in keys}
    if isinstance(value, list):
        return [_without(v, keys) for v in value]
    return value


@pytest.mark.parametrize("options", [GRID, PHYSICS], ids=["grid", "physics"])
def test_the_paper_learner_through_the_environment_is_rover_sim_run(options, tmp_path) -> None:
    """The active learner driven through the environment ("cell" actions) takes the same
    samples as `rover-sim run --strategy active` with the same seed, and the episode's
    folder holds the same metrics.json (timings aside) and a log with the same topics."""
    seed = 3
    run_options = {k: v for k, v in options.items()}
    expected = execute(
        RunConfig(**run_options, strategy="active", horizon="nn", seed=seed), tmp_path / "run", record=True
    )
    env = ExploreEnv(**options, action="cell", seeds_by="agent", out=tmp_path / "env")
    policy = StrategyPolicy(make_strategy("active", horizon="nn"))
    env.reset(seed=seed)
    policy.reset(env.task)
    terminated, steps = False, 0
    while not terminated:
        _, _, terminated, _, info = env.step(policy.action(env.task))
        steps += 1
    assert steps == len(expected["samples"])
    assert _without(info["metrics"]) == _without(expected)
    written = json.loads((tmp_path / "env" / "episode-0000" / "metrics.json").read_text())
    assert _without(written) == _without(json.loads((tmp_path / "run" / "metrics.json").read_text()))
    assert written["strategy"] == "agent" and written["strategy_options"]["action"] == "cell"
    from mcap.reader import make_reader

    def topics(path: Path) -> set[str]:
        with path.open("rb") as stream:
            return {channel.topic for channel in make_reader(stream).get_summary().channels.values()}

    assert topics(tmp_path / "env" / "episode-0000" / "run.mcap") == topics(tmp_path / "run" / "run.mcap")


def test_neighbour_moves_go_where_they_say() -> None:
    env = ExploreEnv(**GRID)
    observation, info = env.reset(seed=1)
    here = np.array(info["rover_cell"])
    assert observation["rover"][tuple(here)] == 1 and observation["rover"].sum() == 1
    mask = env.task.action_mask()
    action = int(np.flatnonzero(mask)[0])
    observation, _, _, _, info = env.step(action)
    assert np.array_equal(info["rover_cell"], here + np.array(MOVES[action]))
    assert observation["sampled"][tuple(info["rover_cell"])] == 1


def test_a_move_off_the_map_is_replaced_as_a_strategy_s_would_be() -> None:
    env = ExploreEnv(**{**GRID, "samples": 30}, mask_sampled=False)
    env.reset(seed=0)
    # Walk to the southern edge, then try to go further south.
    south = MOVES.index((-1, 0))
    while env.task.action_mask()[south]:
        env.step(south)
    _, _, _, _, info = env.step(south)
    assert "off the map" in info["sample"]["rejected_waypoint"]


def test_budget_ends_the_episode() -> None:
    env = ExploreEnv(**{**GRID, "samples": 40}, budget_distance_m=12.0)
    env.reset(seed=2)
    terminated, steps = False, 0
    while not terminated:
        observation, _, terminated, _, info = env.step(0 if env.task.action_mask()[0] else 4)
        steps += 1
    assert info["ended_by"] == "distance" and info["metrics"]["ended_by"] == "distance"
    assert steps < 40
    assert observation["budget_left"][3] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)


def _integrated_variance_fraction(env: ExploreEnv) -> float:
    """The score the "variance" reward lowers, computed apart from the environment and the
    model's own prediction: the squared-exponential GP's posterior variance, from its
    fitted hyperparameters, at the grid's cells, as a fraction of its outputscale (the
    prior variance), averaged over the cells."""
    episode, terrain = env.task.run.episode, env.task.terrain
    parameters = episode.model.hyperparameters()
    scale, noise = parameters["outputscale"], parameters["noise"]
    lengths = np.asarray(parameters["lengthscales"])
    X = np.array([s.xy_m for s in episode.samples]) / terrain.metres_per_unit / lengths
    G = terrain.grid_xy_m / terrain.metres_per_unit / lengths

    def kernel(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return scale * np.exp(-0.5 * ((a[:, None, :] - b[None, :, :]) ** 2).sum(-1))

    cross = kernel(G, X)
    solved = np.linalg.solve(kernel(X, X) + noise * np.eye(len(X)), cross.T)
    variance = scale - np.einsum("ij,ji->i", cross, solved)
    return float(np.mean(np.clip(variance / scale, 0.0, 1.0)))


def test_the_default_reward_is_the_fall_of_the_integrated_variance_less_the_costs() -> None:
    """Each reward is the drop of the integrated variance (a fraction of the prior's, an
    independent computation) less the weight times the metres of this step (the grid
    rover's straight move from where it stood), not of the whole path so far."""
    env = ExploreEnv(**GRID, distance_weight_per_m=0.01)
    observation, info = env.reset(seed=6)
    assert len(info["seed_samples"]) == GRID["seed_samples"] and observation["fitted"][0] == 1
    previous = _integrated_variance_fraction(env)
    assert float(np.mean(observation["variance"][observation["has_data"] == 1])) == pytest.approx(
        previous, rel=1e-6
    )
    env.action_space.seed(6)
    here = env.task.run.episode.position.copy()
    for _ in range(6):
        _, reward, terminated, _, info = env.step(env.action_space.sample())
        there = np.array(info["sample"]["xy"])
        step_m = float(np.linalg.norm(there - here))
        assert info["distance_m"] == pytest.approx(step_m, abs=1e-12)
        now = _integrated_variance_fraction(env)
        assert info["score"] == pytest.approx(now, abs=1e-6)
        assert reward == pytest.approx(previous - now - 0.01 * step_m, abs=1e-6)
        previous, here = now, there


def _episode_return(seed: int, policy: str, **options) -> tuple[float, float]:  # type: ignore[no-untyped-def]
    """(the return, the final integrated variance fraction) of one episode."""
    env = ExploreEnv(**{**GRID, "samples": 20}, **options)
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    total, terminated = 0.0, False
    while not terminated:
        mask = env.task.action_mask()
        action = int(np.flatnonzero(mask)[0]) if policy == "first" else int(rng.choice(np.flatnonzero(mask)))
        _, reward, terminated, _, info = env.step(action)
        total += reward
    return total, info["score"]


def test_no_policy_raises_its_return_but_by_lowering_its_final_integrated_variance() -> None:
    """The return is what the environment's seed samples left less the final integrated
    variance: between any two policies on one seed, the difference of returns is the
    difference of final variances, exactly, so where the first samples go cannot buy
    return (the reward of the issue's gamed agent did not have this)."""
    for seed in (0, 1):
        outcomes = [_episode_return(seed, policy) for policy in ("first", "random")]
        (return_a, final_a), (return_b, final_b) = outcomes
        assert final_a != final_b
        assert return_a - return_b == pytest.approx(final_b - final_a, abs=1e-9)
    # With the agent placing the seeds the score starts at the prior's 1: return = 1 - final.
    total, final = _episode_return(0, "random", seeds_by="agent")
    assert total == pytest.approx(1.0 - final, abs=1e-9)


def test_the_oracle_reward_is_opt_in() -> None:
    """The "rms" reward uses the true field (the RMS error as a fraction of the field's
    standard deviation); the default never does."""
    env = ExploreEnv(**GRID, reward="rms")
    env.reset(seed=6)
    spread = float(np.std(env.task.terrain.truth))
    previous = env.task.run.episode.rms[-1] / spread
    env.action_space.seed(0)
    for _ in range(6):
        _, reward, _, _, info = env.step(env.action_space.sample())
        assert reward == pytest.approx(previous - info["rms"] / spread, abs=1e-12)
        previous = info["rms"] / spread


def test_costs_per_budget_are_shares_of_the_budget() -> None:
    env = ExploreEnv(**GRID, budget_distance_m=200.0, distance_weight_per_budget=2.0)
    env.reset(seed=1)
    before = env.task._score_now
    _, reward, _, _, info = env.step(int(np.flatnonzero(env.task.action_mask())[0]))
    assert reward == pytest.approx(before - info["score"] - 2.0 * info["distance_m"] / 200.0, abs=1e-12)


@pytest.mark.slow
def test_physics_steps_pay_in_joules(tmp_path) -> None:
    env = ExploreEnv(**PHYSICS, energy_weight_per_kj=0.5, seeds_by="agent")
    env.reset(seed=1)
    _, reward, _, _, info = env.step(2)
    assert info["energy_j"] > 0
    assert reward == pytest.approx(-0.5 * info["energy_j"] / 1000.0)  # no fit yet: no variance term
    assert info["energy_j"] == pytest.approx(sum(info["sample"]["cost"][k] for k in info["sample"]["cost"]
                                                 if k.endswith("_j")))  # fmt: skip


def test_an_early_reset_leaves_a_readable_log_and_no_metrics(tmp_path) -> None:
    env = ExploreEnv(**GRID, out=tmp_path)
    env.reset(seed=0)
    env.step(0)
    env.reset(seed=1)
    env.close()
    first = tmp_path / "episode-0000"
    assert (first / "run.mcap").exists() and not (first / "metrics.json").exists()
    from mcap.reader import make_reader

    with (first / "run.mcap").open("rb") as stream:
        assert make_reader(stream).get_summary() is not None


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"strategy": "snake"}, "the agent chooses the waypoints"),
        ({"seed": 3}, "reset"),
        ({"terrian": "parabola"}, "not a run option"),
        ({"action": "jump"}, "neighbour, cell"),
        ({"reward": "truth"}, "variance, rms"),
        ({"seeds_by": "oracle"}, "environment, agent"),
        ({"mask_sampled": 1}, "True or False"),
        ({"world_option": "colour"}, "not an option of the terrain 'parabola'"),
        ({"mode": "grid", "distance_weight_per_budget": 1.0}, "give budget_distance_m too"),
        ({"energy_weight_per_kj": float("nan")}, "finite"),
        ({"mode": "grid", "budget_energy_j": 10.0}, "physics only"),
        ({"samples": 0}, "samples"),
        ({"mode": "grid", "energy_weight_per_kj": 0.5}, "physics mode only"),
        ({"distance_weight_per_m": -1.0}, "at least 0"),
        ({"overwrite": "no"}, "True or False"),
        ({"dem": "/nonexistent/dem.tif"}, "/nonexistent/dem.tif"),
    ],
)
def test_bad_options_name_what_is_accepted(options, message) -> None:
    from rover_sim.errors import USER_ERRORS

    with pytest.raises(USER_ERRORS, match=message):
        ExploreEnv(**options)


@pytest.mark.parametrize("seed", [None, -1, 1.5, "3", True])
def test_a_dm_env_seed_must_be_a_natural_number(seed) -> None:
    with pytest.raises(UserError, match="seed must be an integer of at least 0"):
        ExploreEnvironment(seed=seed, **GRID)


def test_bad_actions_are_refused() -> None:
    env = ExploreEnv(**GRID)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    env.reset(seed=0)
    for bad in (8, -1, 1.5, 1.0, True, np.float32(2.0), np.array([1]), "north", None):
        with pytest.raises(ValueError, match=r"\[0, 8\)"):
            env.step(bad)
    env.step(np.int64(3))  # numpy integers and 0-d integer arrays are integers
    env.step(np.array(2))
    dm = ExploreEnvironment(**GRID)
    dm.reset()
    with pytest.raises(ValueError, match=r"\[0, 8\)"):
        dm.step(1.7)


def test_every_run_option_is_an_environment_option() -> None:
    """Each option of `rover-sim run` but a strategy's and the seed is accepted by name,
    and reaches the run's configuration."""
    import dataclasses

    from rover_sim.envs.task import STRATEGY_OPTIONS, ExploreTask, run_options_of_env

    names = {o.name for o in run_options_of_env()}
    assert names == {f.name for f in dataclasses.fields(RunConfig)} - {*STRATEGY_OPTIONS, "seed"}
    given = {"mode": "grid", "samples": 11, "noise_variance": 0.01, "seed_samples": 4,
             "budget_distance_m": 30.0, "terrain_options": {"grid_size": 11}, "model_options": {"max_iterations": 20}}  # fmt: skip
    task = ExploreTask(terrain="parabola", **given)
    for name, value in given.items():
        assert getattr(task.config, name) == value
    physics = ExploreTask(terrain="parabola", world_scale=0.5, speed_limit_m_s=0.1, soil="lunar-regolith",
                          body="moon", rover="sojourner", timestep_s=0.004, budget_energy_j=1e5,
                          budget_time_s=600.0)  # fmt: skip
    assert physics.config.soil == "lunar-regolith" and physics.config.budget_time_s == 600.0
    with pytest.raises(Exception, match="max_iterations"):  # checked when made, not at the first reset
        ExploreTask(terrain="parabola", mode="grid", model_options={"max_iterations": 0})


def test_the_docs_describe_every_observation_entry_and_option() -> None:
    from rover_sim.envs.task import OBSERVATION_KEYS, ExploreTask

    text = (Path(__file__).resolve().parents[1] / "docs" / "environments.md").read_text()
    task = ExploreTask(terrain="parabola", mode="grid")
    assert list(task.layout) == list(OBSERVATION_KEYS)
    for key, meaning in OBSERVATION_KEYS.items():
        row = next(line for line in text.splitlines() if line.startswith(f"| `{key}` |"))
        assert meaning in row, key
        assert np.dtype(task.layout[key].dtype).name in row, key
    import inspect

    for name in inspect.signature(ExploreTask).parameters:
        if name != "run_options":
            assert f"| `{name}` |" in text, name


def test_human_rendering_is_the_live_viewer_and_needs_a_display(monkeypatch) -> None:
    from rover_sim.records.viewer import ViewerUnavailable

    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ViewerUnavailable, match="no display"):
        ExploreEnv(render_mode="human", **PHYSICS)
    with pytest.raises(UserError, match="physics only"):
        ExploreEnv(render_mode="human", **GRID)


def test_a_vector_of_environments_steps_and_resets_itself() -> None:
    """Gymnasium's vector API over the registered id: two seeds at once, and the finished
    episodes start again on their own (autoreset)."""
    import rover_sim  # noqa: F401  (registers the id)

    envs = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", **GRID)
    observations, _ = envs.reset(seed=[1, 2])
    assert observations["mean"].shape == (2, 21, 21)
    assert not np.array_equal(observations["rover"][0], observations["rover"][1])
    envs.action_space.seed(0)
    ended = np.zeros(2, dtype=bool)
    for _ in range(GRID["samples"]):
        _, _, terminated, truncated, _ = envs.step(envs.action_space.sample())
        ended |= terminated
        assert not truncated.any()
    assert ended.all()
    envs.close()


def test_action_masks_for_masked_learners() -> None:
    env = ExploreEnv(**GRID)
    _, info = env.reset(seed=0)
    assert env.action_masks().dtype == bool
    assert np.array_equal(env.action_masks(), info["action_mask"].astype(bool))


def test_a_move_into_a_cell_without_data_is_replaced_and_recorded(tmp_path) -> None:
    """A cell the map has no data for is no waypoint: as for a move off the map, the rover
    goes to the nearest unsampled cell and the sample says why."""
    plugin = tmp_path / "holed.py"
    plugin.write_text(
        "import numpy as np\n"
        "from terrains.base import Raster, terrain_from_rasters\n"
        "def holed():\n"
        "    axis = np.arange(-24.0, 24.0 + 1e-9, 0.25)\n"
        "    x, y = np.meshgrid(axis, axis)\n"
        "    z, science = 0.01 * x, x / 48 + 0.5\n"
        "    hole = (np.abs(x) <= 2.0) & (np.abs(y) <= 2.0)\n"
        "    z[hole] = science[hole] = np.nan\n"
        "    grid = dict(centre_xy_m=(0.0, 0.0), grid_size=9, grid_spacing_m=5.0, metres_per_unit=1.0,\n"
        "                science_blind_stride=1)\n"
        "    raster = lambda v: Raster(v, axis[0], axis[0], 0.25, 0.25)\n"
        "    return terrain_from_rasters('holed', raster(z), raster(science), **grid)\n"
    )
    env = ExploreEnv(terrain=f"{plugin}:holed", mode="grid", samples=12, seed_samples=3, action="cell")
    observation, info = env.reset(seed=0)
    assert observation["has_data"][4, 4] == 0 and info["action_mask"][4 * 9 + 4] == 0
    observation, _, _, _, info = env.step(4 * 9 + 4)
    assert info["sample"]["rejected_waypoint"].startswith("a cell the map has no data for (row 4, col 4)")
    assert tuple(info["rover_cell"]) != (4, 4)
    assert observation["has_data"][tuple(info["rover_cell"])] == 1


def test_environments_side_by_side_write_episodes_of_their_own(tmp_path) -> None:
    import rover_sim  # noqa: F401  (registers the id)

    out = tmp_path / "vec"
    envs = gymnasium.make_vec(ENV_ID, num_envs=2, vectorization_mode="sync", out=out, **GRID)
    envs.reset(seed=[1, 2])
    for _ in range(GRID["samples"] - GRID["seed_samples"]):  # to the end, no further (autoreset)
        envs.step(envs.action_space.sample())
    envs.close()
    seeds = sorted(json.loads((folder / "metrics.json").read_text())["seed"] for folder in out.iterdir())
    assert seeds == [1, 2], sorted(p.name for p in out.iterdir())
    with pytest.raises(UserError, match="already holds episodes"):
        ExploreEnv(out=out, **GRID)
    before = sorted(p.name for p in out.iterdir())
    with pytest.raises(Exception, match="terrian|not a run option"):
        ExploreEnv(out=out, overwrite=True, terrian="parabola")  # bad input deletes nothing
    assert sorted(p.name for p in out.iterdir()) == before
    ExploreEnv(out=out, overwrite=True, **GRID)
    assert list(out.iterdir()) == []


def test_a_failed_reset_leaves_no_episode_to_step(tmp_path, monkeypatch) -> None:
    env = ExploreEnv(**GRID, out=tmp_path)
    env.reset(seed=0)
    env.step(0)

    def refuse(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise UserError("no room")

    monkeypatch.setattr("rover_sim.envs.task.start_run", refuse)
    with pytest.raises(UserError, match="no room"):
        env.reset(seed=1)
    with pytest.raises(RuntimeError, match="call reset"):
        env.step(0)


# -- what a learning library needs: SB3's checker, masks, a world per episode -----------------


def _sb3_warnings(env: ExploreEnv) -> list[str]:
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(env, warn=True)  # an error raises
    return [str(w.message) for w in caught if "stable_baselines3" in w.filename or "gymnasium" in w.filename]


def test_stable_baselines3_takes_the_spaces_as_they_are() -> None:
    """SB3's own check_env, warnings on: no error. Every Box is float32 with finite
    bounds, 1-D or 2-D, so nothing is mistaken for an image and `VecNormalize` needs no
    ``norm_obs_keys``. ``flatten=True`` leaves no warning at all; the 2-D layers leave one
    warning each, SB3's advice to flatten them for its MLP policies (kept 2-D for a
    convolutional policy; its MultiInputPolicy flattens them itself)."""
    flat = ExploreEnv(**GRID, flatten=True)
    assert _sb3_warnings(flat) == []
    assert all(len(box.shape) == 1 for box in flat.observation_space.values())
    for options in (GRID, {**GRID, "action": "cell"}):
        env = ExploreEnv(**options)
        left = _sb3_warnings(env)
        layers = [key for key, box in env.observation_space.items() if len(box.shape) == 2]
        assert len(left) == len(layers) == 10, left
        assert all("unconventional shape (neither an image, nor a 1D vector)" in w for w in left), left
        space = env.observation_space
        assert all(
            isinstance(box, gymnasium.spaces.Box) and box.dtype == np.float32 for box in space.values()
        )
        assert all(np.isfinite(box.low).all() and np.isfinite(box.high).all() for box in space.values())


def test_masked_learners_reach_the_masks_through_gym_make_and_vector_envs() -> None:
    from sb3_contrib.common.maskable.utils import get_action_masks
    from stable_baselines3.common.env_util import make_vec_env

    import rover_sim  # noqa: F401  (registers the id)

    env = gymnasium.make(ENV_ID, **GRID)
    _, info = env.reset(seed=0)
    np.testing.assert_array_equal(get_action_masks(env), info["action_mask"].astype(bool))
    vector = make_vec_env(ENV_ID, n_envs=2, seed=0, env_kwargs=GRID)
    vector.reset()
    masks = get_action_masks(vector)
    assert masks.shape == (2, 8) and masks.dtype == bool and masks.any(axis=1).all()
    vector.close()


def test_sampled_cells_are_masked_unless_asked_not_to() -> None:
    env = ExploreEnv(**{**GRID, "samples": 40}, action="cell")
    observation, info = env.reset(seed=2)
    sampled = np.flatnonzero(observation["sampled"].reshape(-1))
    assert len(sampled) == GRID["seed_samples"]
    assert not info["action_mask"][sampled].any()
    assert info["action_mask"].sum() == 441 - len(sampled)
    unmasked = ExploreEnv(**{**GRID, "samples": 40}, action="cell", mask_sampled=False)
    _, info = unmasked.reset(seed=2)
    assert info["action_mask"].all()
    # Neighbour moves: where every neighbour is sampled, they are all allowed again.
    walker = ExploreEnv(**{**GRID, "samples": 40})
    walker.reset(seed=2)
    task = walker.task
    row, col = task._rover_cell()
    for d_row, d_col in MOVES:  # sample the whole ring around the rover, then come back
        task.run.episode.step(task.terrain.grid_xy_m[task._cell_of[row + d_row, col + d_col]])
    task.run.episode.step(task.terrain.grid_xy_m[task._cell_of[row, col]])
    assert task._rover_cell() == (row, col)
    assert task.action_mask().all()


def test_the_environment_takes_the_seed_samples_the_paper_learner_takes() -> None:
    """``seeds_by="environment"``: `reset` takes the samples before the first fit, the same
    `rover-sim run --strategy active` takes with the seed; the agent's actions start at a
    fitted model."""
    expected = execute(RunConfig(**GRID, strategy="active", horizon="nn", seed=4), None)
    env = ExploreEnv(**GRID)
    observation, info = env.reset(seed=4)
    seeds = info["seed_samples"]
    assert [s["xy"] for s in seeds] == [s["xy"] for s in expected["samples"][: GRID["seed_samples"]]]
    assert observation["fitted"][0] == 1 and observation["budget_left"][0] == pytest.approx(1 - 3 / 12)


def test_a_new_world_per_episode_and_test_worlds_apart_from_training_ones() -> None:
    train = ExploreEnv(terrain="random-field", terrain_options={"resolution_m": 2.0}, mode="grid", samples=12)
    assert train.task.config.samples == 12
    train.reset(seed=1)
    first = train.task.terrain
    train.reset(seed=2)
    assert (
        first.name == "random-field(field_seed=1)" and train.task.terrain.name == "random-field(field_seed=2)"
    )
    assert not np.array_equal(first.truth, train.task.terrain.truth)
    train.reset(seed=1)
    np.testing.assert_array_equal(train.task.terrain.truth, first.truth)
    test = ExploreEnv(
        terrain="random-field", terrain_options={"resolution_m": 2.0, "split": "test"}, mode="grid"
    )
    test.reset(seed=1)
    assert test.task.terrain.name == "random-field(field_seed=1, split=test)"
    assert not np.array_equal(test.task.terrain.truth, first.truth)
    # A world given by its option stays that world; world_option=None keeps one world.
    fixed = ExploreEnv(
        terrain="random-field", terrain_options={"resolution_m": 2.0, "field_seed": 9}, mode="grid"
    )
    fixed.reset(seed=1)
    assert fixed.task.terrain.name == "random-field(field_seed=9)"
    one = ExploreEnv(
        terrain="random-field", terrain_options={"resolution_m": 2.0}, mode="grid", world_option=None
    )
    one.reset(seed=5)
    assert one.task.terrain.name == "random-field"
    # The lunar swaths' generator, by name.
    lunar = ExploreEnv(terrain="lunar-3km", mode="grid", world_option="seed", samples=12)
    lunar.reset(seed=3)
    assert lunar.task.terrain.name == "lunar-3km(seed=3)"


def test_the_default_sample_count_suits_learning() -> None:
    from rover_sim.envs.task import DEFAULT_ENV_SAMPLES

    assert ExploreEnv(terrain="parabola", mode="grid").task.config.samples == DEFAULT_ENV_SAMPLES == 60
    small = ExploreEnv(terrain="parabola", terrain_options={"grid_size": 5}, mode="grid")
    assert small.task.config.samples == 25


def test_the_trained_baseline_runs_end_to_end_in_smoke_mode(tmp_path) -> None:
    """`python -m rover_sim.examples.train_ppo --smoke`: trains MaskablePPO a few steps on
    training fields and tests it, random and the active learner on held-out ones."""
    from rover_sim.examples import train_ppo

    assert train_ppo.main(["--smoke", "--out", str(tmp_path)]) == 0
    document = json.loads((tmp_path / "results.json").read_text())
    assert document["timesteps"] >= 128 and document["test_fields"] == 2
    assert set(document["final_rms"]) == {"ppo", "random", "active"}
    assert all(len(v) == 2 and all(0 < x < 10 for x in v) for v in document["final_rms"].values())
    assert (tmp_path / "policy.zip").stat().st_size > 0
    assert "| MaskablePPO |" in (tmp_path / "results.md").read_text()
