"""Train sb3-contrib's MaskablePPO to explore, on a new random field every episode, and test
it on held-out fields against a random policy and the paper's active learner.

    python -m rover_sim.examples.train_ppo                     # 30 minutes of training on 2 cores
    python -m rover_sim.examples.train_ppo --minutes 5 --out runs/ppo
    python -m rover_sim.examples.train_ppo --smoke             # seconds: CI runs this

The environment is ``rover_sim/Explore-v0`` in grid mode on ``random-field`` (a 2 m raster,
60 samples, neighbour moves, sampled cells masked, the default reward: the fall of the
model's integrated variance as a fraction of its prior's). Training episodes draw their
fields from the ``train`` split (each reset draws a new seed); the test runs the 20 fields
of seeds 0-19 of the ``test`` split, which no training episode can draw. Every policy starts
from the same seed samples (the environment takes them). The active learner is
``rover-sim run --strategy active --horizon nn`` on the same fields and seeds. The GP's
hyperparameters are optimised every ``--refit-every`` samples (the fast step; 10 by
default here, for training speed), for every policy alike.

Writes ``OUT/results.json``, ``OUT/results.md`` (the table) and ``OUT/policy.zip``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

#: The held-out fields: seeds 0..N-1 of the test split.
TEST_FIELDS = 20
#: The targets the issue fixed before training (final RMS on the held-out fields).
TARGET_OF_ACTIVE, TARGET_OF_RANDOM = 1.5, 0.5


def _options(samples: int, refit_every: int, split: str) -> dict[str, Any]:
    return {
        "terrain": "random-field",
        "terrain_options": {"resolution_m": 2.0, "split": split},
        "mode": "grid",
        "samples": samples,
        "model_options": {"refit_every": refit_every},
        "flatten": True,
    }


def _training_env(**options: Any) -> Any:
    """One training environment, in its own process: with one torch thread, as the trainer
    has. Two workers with torch's default thread count each on a 2-core machine ran 3.5x
    slower (63 against 222 steps/s), their threads waiting on each other's cores."""
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    return gym.make("rover_sim/Explore-v0", **options)


def _summary(values: list[float]) -> dict[str, float | None]:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return {"mean": None, "sd": None}
    return {"mean": float(np.mean(finite)), "sd": float(np.std(finite))}


def evaluate(policy: Any, samples: int, refit_every: int, fields: int) -> dict[str, list[float]]:
    """Final RMS on each held-out field of the trained ``policy`` (deterministic, masked),
    a random masked policy, and the active learner."""
    from rover_sim.envs.gym import ExploreEnv
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import execute

    options = _options(samples, refit_every, "test")
    env = ExploreEnv(**options)
    final: dict[str, list[float]] = {"ppo": [], "random": [], "active": []}
    for seed in range(fields):
        for name in ("ppo", "random"):
            observation, info = env.reset(seed=seed)
            rng = np.random.default_rng(seed)
            terminated = False
            while not terminated:
                mask = env.action_masks()
                if name == "ppo":
                    action, _ = policy.predict(observation, action_masks=mask, deterministic=True)
                    action = int(action)
                else:
                    action = int(rng.choice(np.flatnonzero(mask)))
                observation, _, terminated, _, info = env.step(action)
            final[name].append(float(info["metrics"]["rms"][-1]))
        run_options = {k: v for k, v in options.items() if k != "flatten"}
        run_options["terrain_options"] = {**options["terrain_options"], "field_seed": seed}
        config = RunConfig(**run_options, strategy="active", horizon="nn", seed=seed)
        final["active"].append(float(execute(config, None)["rms"][-1]))
    env.close()
    return final


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=30.0, help="training wall time (default 30)")
    parser.add_argument("--samples", type=int, default=60)
    parser.add_argument("--refit-every", type=int, default=10)
    parser.add_argument("--envs", type=int, default=2, help="environments side by side, one process each")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="runs/ppo")
    parser.add_argument("--smoke", action="store_true", help="seconds: a few hundred steps, 2 test fields")
    args = parser.parse_args(argv)
    try:
        import torch
        from sb3_contrib import MaskablePPO
        from stable_baselines3.common.callbacks import BaseCallback
        from stable_baselines3.common.env_util import make_vec_env
        from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv
    except ImportError as error:
        print(f"train_ppo: needs the rl extra (pip install -e '.[rl]'): {error}", file=sys.stderr)
        return 2
    import rover_sim.envs.gym  # noqa: F401  (registers rover_sim/Explore-v0)

    if args.minutes <= 0 or args.samples < 12 or args.refit_every < 1 or args.envs < 1:
        print(
            "train_ppo: --minutes must be > 0, --samples >= 12, --refit-every and --envs >= 1",
            file=sys.stderr,
        )
        return 2
    torch.set_num_threads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    samples, fields = (15, 2) if args.smoke else (args.samples, TEST_FIELDS)
    train_options = _options(samples, args.refit_every, "train")
    vector_class = DummyVecEnv if args.smoke or args.envs == 1 else SubprocVecEnv
    envs = make_vec_env(_training_env, n_envs=args.envs, seed=args.seed, env_kwargs=train_options,
                        vec_env_cls=vector_class)  # fmt: skip
    steps_per_update = 64 if args.smoke else 512
    model = MaskablePPO("MultiInputPolicy", envs, n_steps=steps_per_update, batch_size=64, gamma=0.99,
                        seed=args.seed, verbose=0, device="cpu")  # fmt: skip
    limit_s = 20.0 if args.smoke else 60.0 * args.minutes

    class WallClock(BaseCallback):
        """Stops training at the wall-time limit and prints progress once a minute."""

        def __init__(self) -> None:
            super().__init__()
            self.started = time.perf_counter()
            self.shown = self.started

        def _on_step(self) -> bool:
            now = time.perf_counter()
            if now - self.shown >= 60.0:
                self.shown = now
                print(f"  {self.num_timesteps} steps, {(now - self.started) / 60:.1f} min", file=sys.stderr,
                      flush=True)  # fmt: skip
            return now - self.started < limit_s

    print(f"training MaskablePPO for up to {limit_s / 60:.1f} min on {args.envs} environment(s) ...",
          file=sys.stderr, flush=True)  # fmt: skip
    started = time.perf_counter()
    clock = WallClock()
    model.learn(total_timesteps=128 if args.smoke else 10**9, callback=clock)
    train_s = time.perf_counter() - started
    envs.close()
    model.save(out / "policy.zip")
    print(f"evaluating on {fields} held-out fields ...", file=sys.stderr, flush=True)
    final = evaluate(model, samples, args.refit_every, fields)
    summary = {name: _summary(values) for name, values in final.items()}
    ppo, random, active = (summary[n]["mean"] for n in ("ppo", "random", "active"))
    targets = {
        f"final RMS at most {TARGET_OF_ACTIVE}x the active learner's": None
        if ppo is None or active is None
        else ppo <= TARGET_OF_ACTIVE * active,
        f"final RMS at most {TARGET_OF_RANDOM}x random's": None
        if ppo is None or random is None
        else ppo <= TARGET_OF_RANDOM * random,
    }
    document = {
        "timesteps": int(model.num_timesteps),
        "train_s": train_s,
        "samples": samples,
        "refit_every": args.refit_every,
        "test_fields": fields,
        "final_rms": final,
        "summary": summary,
        "targets_kept": targets,
        "smoke": args.smoke,
    }
    (out / "results.json").write_text(json.dumps(document, indent=1) + "\n")
    lines = [
        f"MaskablePPO, {model.num_timesteps} steps in {train_s / 60:.1f} min; final RMS on {fields} held-out "
        f"random fields ({samples} samples, GP refit every {args.refit_every}):",
        "",
        "| policy | final RMS (mean ± sd) |",
        "|---|---|",
    ]
    for name, label in (
        ("ppo", "MaskablePPO"),
        ("random", "random masked"),
        ("active", "active learner (nn)"),
    ):
        row = summary[name]
        lines.append(
            f"| {label} | {row['mean']:.4f} ± {row['sd']:.4f} |"
            if row["mean"] is not None
            else f"| {label} | n/a |"
        )
    lines += ["", *[f"- {target}: {'kept' if kept else 'missed' if kept is not None else 'n/a'}"
                    for target, kept in targets.items()]]  # fmt: skip
    (out / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
