"""Roll out a random policy and the paper's active learner through the Gymnasium
environment, and print their metrics side by side.

    python -m rover_sim.examples.env_rollout            # physics, the parabola, 3 seeds
    python -m rover_sim.examples.env_rollout --mode grid --terrain townsend --seeds 0 1 2 3
    python -m rover_sim.examples.env_rollout --smoke    # seconds: CI runs this

Both start from the seed samples the environment takes (those of the paper's learner).
The random policy then moves to a random one of the 8 neighbouring cells the map has that
it has not sampled (the environment's ``action_mask``); the learner is the ``active``
strategy plugin, driven with "cell" actions (`rover_sim.envs.task.StrategyPolicy`).
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from rover_sim.envs.gym import ExploreEnv
from rover_sim.envs.task import StrategyPolicy
from rover_sim.registry import make_strategy


def _rollout(env: ExploreEnv, seed: int, policy) -> dict:  # type: ignore[no-untyped-def]
    """One episode of ``policy`` (``reset(env)``, then ``policy(env, info)`` gives each
    action). Returns the episode's summary row."""
    _, info = env.reset(seed=seed)
    policy.reset(env)
    total_reward, terminated = 0.0, False
    while not terminated:
        _, reward, terminated, _, info = env.step(policy(env, info))
        total_reward += reward
    metrics = info["metrics"]
    energy = metrics.get("battery_energy_j")
    return {
        "final_rms": metrics["rms"][-1],
        "mean_variance": metrics["mean_variance"][-1],
        "samples": len(metrics["samples"]),
        "distance_m": metrics["grid_distance_m"][-1]
        if metrics["mode"] == "grid"
        else metrics["physical_distance_m"][-1],
        "energy_kj": None if energy is None else energy / 1000.0,
        "failed_legs": sum(metrics["failed_legs"].values()) if metrics["mode"] == "physics" else None,
        "reward": total_reward,
    }


class RandomNeighbour:
    """A random one of the valid neighbour moves, from its own seeded generator."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)

    def reset(self, env: ExploreEnv) -> None:
        pass

    def __call__(self, env: ExploreEnv, info: dict) -> int:
        valid = np.flatnonzero(info["action_mask"])
        return int(self.rng.choice(valid)) if valid.size else 0


class Learner:
    """The paper's active learner (nearest-neighbour horizon) as a policy."""

    def __init__(self) -> None:
        self.policy = StrategyPolicy(make_strategy("active", horizon="nn"))

    def reset(self, env: ExploreEnv) -> None:
        self.policy.reset(env.task)

    def __call__(self, env: ExploreEnv, info: dict) -> int:
        return self.policy.action(env.task)


def _mean(values: list) -> str:
    known = [v for v in values if v is not None and math.isfinite(v)]
    if not known:
        return "n/a"
    return f"{np.mean(known):.4g}" + (f" ± {np.std(known):.2g}" if len(known) > 1 else "")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--terrain", default="parabola")
    parser.add_argument("--mode", default="physics", choices=("physics", "grid"))
    parser.add_argument("--samples", type=int, default=30)
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    parser.add_argument("--world-scale", type=float, default=None)
    parser.add_argument("--energy-weight", type=float, default=0.0, help="reward weight per kJ (physics)")
    parser.add_argument("--smoke", action="store_true", help="a few seconds: grid and physics, tiny")
    args = parser.parse_args(argv)
    if args.smoke:
        args.samples, args.seeds = 6, [0]
        args.world_scale = 0.25 if args.mode == "physics" else None
    options = {"terrain": args.terrain, "mode": args.mode, "samples": args.samples, "render": False}
    if args.smoke:
        options["seed_samples"] = 3
    if args.world_scale is not None:
        options["world_scale"] = args.world_scale
    if args.mode == "physics":
        options["energy_weight_per_kj"] = args.energy_weight
    rows: dict[str, list[dict]] = {"random": [], "active learner": []}
    random_env = ExploreEnv(**options, action="neighbour")
    learner_env = ExploreEnv(**options, action="cell")
    for seed in args.seeds:
        print(f"seed {seed}: random policy ...", file=sys.stderr, flush=True)
        rows["random"].append(_rollout(random_env, seed, RandomNeighbour(seed)))
        print(f"seed {seed}: active learner ...", file=sys.stderr, flush=True)
        rows["active learner"].append(_rollout(learner_env, seed, Learner()))
    columns = ("final_rms", "mean_variance", "samples", "distance_m", "energy_kj", "failed_legs", "reward")
    print(f"{args.terrain}, {args.mode} mode, {args.samples} samples, seeds {args.seeds}")
    print(f"{'metric':<14}" + "".join(f"{name:>22}" for name in rows))
    for column in columns:
        print(f"{column:<14}" + "".join(f"{_mean([r[column] for r in runs]):>22}" for runs in rows.values()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
