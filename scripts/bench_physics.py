#!/usr/bin/env python3
"""Physics benchmark: real-time factor of the default rover, and how many waypoints it reaches.

The real-time factor is measured on rigid ground and, in the same run, with the wheel-soil
model on (``--soil``, default lunar-regolith): the soil model must keep physics at least
100x real time and cost at most 35 % against rigid (the Wong-Reece wheel's target; the
closed-form wheel before it was held to 25 %). And on the same legs, the cost of recording
the run's log (``run.mcap``: the pose, transform and wheels at every pose period).

Also the real-time factor with rendering on (the run's default frame rate, both cameras, video
encoding included) and the rendering frame rate, and what the physics step trades: the same
legs at several steps, with their speed, slip, energy and stops against the smallest step.

The real-time factor is simulated seconds per wall second while the rover drives a
science-blind snake over the parabola, one core, no rendering, no model fitting (so only
physics and the controller are timed). The reach rate is the fraction of waypoints reached
in a full default run (GP active learner, local horizon) on each terrain.

    python scripts/bench_physics.py                 # RTF + reach rates on parabola, townsend
    python scripts/bench_physics.py --terrains parabola,townsend,lunar-3km
    python scripts/bench_physics.py --smoke         # a few legs, for CI
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

# One core: the real-time factor is quoted per core.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import numpy as np  # noqa: E402


def _snake(
    legs: int, *, timestep_s: float | None = None, observers: list | None = None, soil: str = "rigid"
) -> tuple:
    """Drive ``legs`` legs of the parabola's science-blind snake; (moves, simulated s, wall s)."""
    from rover_sim.registry import make_terrain
    from rover_sim.sim.physics import PhysicsMover, PhysicsOptions
    from rover_sim.sim.soil import make_soil
    from strategies.science_blind import snake_path

    terrain = make_terrain("parabola")
    lookup = {(int(r), int(c)): i for i, (r, c) in enumerate(terrain.grid_cells)}
    order = [lookup[cell] for cell in snake_path(*terrain.grid_shape)][:: terrain.science_blind_stride]
    options = PhysicsOptions() if timestep_s is None else PhysicsOptions(timestep_s=timestep_s)
    mover = PhysicsMover(options=options, observers=observers or [], soil=make_soil(soil))
    mover.reset(terrain, terrain.grid_xy_m[order[0]])
    start_sim = mover.scene.data.time
    start = time.perf_counter()
    moves = [mover.move(terrain.grid_xy_m[cell]) for cell in order[1 : legs + 1]]
    return moves, mover.scene.data.time - start_sim, time.perf_counter() - start


def realtime_factor(legs: int, *, render: bool = False, soil: str = "rigid", record: bool = False) -> dict:
    import tempfile

    from rover_sim.records.film import RunFilm
    from rover_sim.runs.options import RunConfig

    frames = recorder = None
    observers = []
    if record:
        from rover_sim.records.recorder import McapRecorder

        # The run's log as a run writes it between samples: poses, transforms, wheels.
        recorder = McapRecorder(Path(tempfile.mkdtemp()) / "run.mcap", metadata={})
        observers.append(recorder)
    if render:
        from rover_sim.records.render import FrameRecorder

        # The run's default frame rate and cameras, with the videos encoded as in a run.
        frames = FrameRecorder(
            video_dir=tempfile.mkdtemp(), fps=RunConfig().frame_rate_hz, **RunFilm.RENDER_OPTIONS
        )
        observers.append(frames)
    start = time.perf_counter()
    moves, simulated, _ = _snake(legs, observers=observers, soil=soil)
    if frames is not None:
        frames.close()
    if recorder is not None:
        recorder.close()
    wall = time.perf_counter() - start
    row = {
        "name": "physics, parabola snake, "
        + ("rendering at the default frame rate" if render else "no rendering")
        + ("" if soil == "rigid" else f", soil {soil}")
        + (", recording the log" if record else ""),
        "legs": legs,
        "simulated_s": simulated,
        "wall_s": wall,
        "realtime_factor": simulated / wall,
        "reached": sum(move.reached for move in moves) / legs,
    }
    if frames is not None:
        rendered = sum(frames.frames_rendered.values())
        row["frames"] = rendered
        row["render_fps"] = rendered / max(frames.render_seconds, 1e-9)
    return row


def timestep_study(legs: int, steps: list[float]) -> list[dict]:
    """The same snake at each physics step: speed against fidelity.

    Each step's stops, path length, wheel slip and motor energy are compared with those at
    the smallest step, leg by leg.
    """
    runs = {}
    for step in sorted(steps):
        moves, simulated, wall = _snake(legs, timestep_s=step)
        runs[step] = (moves, simulated / wall)
    finest = runs[min(steps)][0]
    finest_path = sum(f.leg.distance_m for f in finest)
    finest_energy = sum(f.leg.energy_j for f in finest)
    rows = []
    for step, (moves, factor) in runs.items():
        stops = np.array([np.linalg.norm(m.xy_m - f.xy_m) for m, f in zip(moves, finest, strict=True)])
        path = sum(m.leg.distance_m for m in moves)
        wheel = sum(m.leg.wheel_distance_m for m in moves)
        energy = sum(m.leg.energy_j for m in moves)
        rows.append({
            "name": f"physics step {step * 1e3:g} ms, parabola snake",
            "timestep_s": step,
            "legs": legs,
            "realtime_factor": factor,
            "reached": sum(m.reached for m in moves) / legs,
            "slip": 1.0 - path / wheel,
            "energy_j": energy,
            "path_m": path,
            "stop_shift_median_m": float(np.median(stops)),
            "stop_shift_max_m": float(stops.max()),
            "path_change": path / finest_path - 1.0,
            "energy_change": energy / finest_energy - 1.0,
        })  # fmt: skip
    return rows


def reach_rate(terrain: str, samples: int | None, world_scale: float | None) -> dict:
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import execute

    config = RunConfig(
        terrain=terrain,
        model="gp",
        strategy="active",
        horizon="local",
        samples=samples,
        world_scale=world_scale,
    )
    started = time.perf_counter()
    document = execute(config, None)
    return {
        "name": f"default run on {terrain}" + (f" (world scale {world_scale})" if world_scale else ""),
        "samples": len(document["samples"]),
        "waypoints_reached": document["waypoints_reached"],
        "failed_legs": document["failed_legs"],
        "grid_distance_m": document["grid_distance_m"][-1],
        "physical_distance_m": document["physical_distance_m"][-1],
        "drive_time_s": document["drive_time_s"][-1],
        "wall_s": time.perf_counter() - started,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--terrains", default="parabola,townsend", help="terrains for the reach-rate runs")
    parser.add_argument("--legs", type=int, default=60, help="legs timed for the real-time factor")
    parser.add_argument("--samples", type=int, help="samples per reach-rate run (default: the paper's)")
    parser.add_argument("--world-scale", type=float, help="world scale for the lunar terrains")
    parser.add_argument("--smoke", action="store_true", help="3 legs and 12-sample runs on the parabola")
    parser.add_argument("--no-render", action="store_true", help="skip the rendering benchmark")
    parser.add_argument(
        "--soil", default="lunar-regolith", help="soil timed against rigid (default lunar-regolith)"
    )
    parser.add_argument(
        "--timesteps",
        default="0.0025,0.005,0.01",
        help="physics steps (s) compared on the same snake, the smallest as reference ('' to skip)",
    )
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = parser.parse_args(argv)
    if args.smoke:
        args.legs, args.samples, args.terrains = 3, 12, "parabola"
    try:
        steps = [float(text) for text in args.timesteps.split(",") if text.strip()]
    except ValueError:
        parser.error(f"--timesteps takes seconds separated by commas, got {args.timesteps!r}")
    from rover_sim.sim.timing import MAX_TIMESTEP_S

    if any(not (0 < step <= MAX_TIMESTEP_S) for step in steps):
        parser.error(f"--timesteps must each be in (0, {MAX_TIMESTEP_S:g}] s, got {args.timesteps!r}")

    import torch

    torch.set_num_threads(1)
    rows = [realtime_factor(args.legs)]
    print(
        f"real-time factor: {rows[0]['realtime_factor']:.0f}x "
        f"({rows[0]['simulated_s']:.0f} s simulated in {rows[0]['wall_s']:.1f} s wall, {args.legs} legs, "
        f"target >= 100x)",
        flush=True,
    )
    if args.soil != "rigid":
        row = realtime_factor(args.legs, soil=args.soil)
        row["rigid_realtime_factor"] = rows[0]["realtime_factor"]
        rows.append(row)
        cost = rows[0]["realtime_factor"] / row["realtime_factor"] - 1
        print(
            f"on {args.soil}: {row['realtime_factor']:.0f}x real time (target >= 100x), "
            f"{100 * cost:+.0f} % time against rigid's {rows[0]['realtime_factor']:.0f}x in this run (target <= +35 %)",
            flush=True,
        )
    # The log's recorder watches every control period: its cost against the same legs unrecorded.
    unrecorded = rows[-1]
    row = realtime_factor(args.legs, soil=args.soil, record=True)
    row["unrecorded_realtime_factor"] = unrecorded["realtime_factor"]
    rows.append(row)
    cost = unrecorded["realtime_factor"] / row["realtime_factor"] - 1
    print(
        f"recording the log (run.mcap) on {args.soil}: {row['realtime_factor']:.0f}x real time, "
        f"{100 * cost:+.0f} % time against unrecorded in this run",
        flush=True,
    )
    if not args.no_render:
        from rover_sim.records.render import gl_backend_available

        available, reason = gl_backend_available()
        if available:
            row = realtime_factor(max(1, args.legs // 3), render=True)
            rows.append(row)
            print(
                f"with rendering: {row['realtime_factor']:.0f}x real time (target >= 20x), "
                f"{row['render_fps']:.1f} frames/s rendered ({row['frames']} frames, chase and overhead, 640x360)",
                flush=True,
            )
        else:
            print(f"rendering skipped: {reason}", flush=True)
    if len(steps) > 1:
        for row in timestep_study(max(1, args.legs // 3), steps):
            rows.append(row)
            print(
                f"{row['name']}: {row['realtime_factor']:.0f}x real time, slip {100 * row['slip']:.2f} %, "
                f"energy {100 * row['energy_change']:+.1f} %, path {100 * row['path_change']:+.2f} %, "
                f"stops moved {100 * row['stop_shift_median_m']:.1f} cm median "
                f"({100 * row['stop_shift_max_m']:.1f} cm max) against {1e3 * min(steps):g} ms",
                flush=True,
            )
    for terrain in [t for t in args.terrains.split(",") if t]:
        scale = args.world_scale if terrain.startswith("lunar") else None
        row = reach_rate(terrain, args.samples, scale)
        rows.append(row)
        failed = {k: v for k, v in row["failed_legs"].items() if v}
        print(
            f"{row['name']}: {100 * row['waypoints_reached']:.1f} % of {row['samples']} waypoints reached "
            f"(target >= 95 %), failed legs {failed or 'none'}; grid {row['grid_distance_m']:.0f} m, "
            f"driven {row['physical_distance_m']:.0f} m, {row['drive_time_s'] / 60:.0f} min simulated, "
            f"{row['wall_s']:.0f} s wall",
            flush=True,
        )
    if args.json:
        with open(args.json, "w") as stream:
            json.dump(rows, stream, indent=1, default=float)
    return 0 if np.isfinite(rows[0]["realtime_factor"]) else 1


if __name__ == "__main__":
    sys.exit(main())
