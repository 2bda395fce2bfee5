"""The ``rover-sim`` command line."""

from __future__ import annotations

import argparse
import dataclasses
import errno
import json
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rover_sim.errors import USER_ERRORS, UserError

__all__ = ["main"]

DEMO_SAMPLES = 60


def _add_run_options(parser: argparse.ArgumentParser, *, single: bool = True) -> None:
    """Every run option's flag (`rover_sim.runs.options`), and the output flags."""
    from rover_sim.runs.options import add_flags

    add_flags(parser, exclude=() if single else ("model", "strategy", "seed", "render", "view", "live"))
    output = parser.add_argument_group("output")
    output.add_argument("--overwrite", action="store_true", help="replace an earlier run in --out")
    output.add_argument("--quiet", action="store_true", help="no progress bar")


def _config(args: argparse.Namespace):  # type: ignore[no-untyped-def]
    from rover_sim.runs.options import config_from_flags

    return config_from_flags(args)


def _run(args: argparse.Namespace) -> int:
    from rover_sim.runs.run import ProgressBar, execute

    config = _config(args)
    callbacks = [] if args.quiet else [ProgressBar(f"{config.model}/{config.strategy}")]
    out = Path(args.out)
    try:
        document = execute(config, out, overwrite=args.overwrite, callbacks=callbacks)
    except KeyboardInterrupt:
        log = out / "run.mcap"
        bag = f", `rover-sim export ros2 {out}` writes its bag" if config.ros2 else ""
        where = (
            f"the log so far is in {log} (`rover-sim report {out}` rebuilds its metrics{bag}); "
            if log.exists() else ""
        )  # fmt: skip
        print(f"rover-sim: run interrupted; {where}run again with --overwrite to start over", file=sys.stderr)
        return 130
    if config.samples is not None and config.samples <= config.seed_samples:
        # Said once the run stands (a refused one says only why), before its summary.
        print(
            f"rover-sim: warning: --samples {config.samples} takes no more than the {config.seed_samples} seed "
            "samples, so the strategy never proposed a waypoint with a model to go by; give more samples, "
            "or fewer with --seed-samples",
            file=sys.stderr,
        )
    print(_summary(document, out))
    return 0


def _summary(document: dict, out: Path) -> str:
    """A few lines a newcomer can read."""
    from rover_sim.episode.budget import BUDGET_KEYS, ENERGY_TERMS
    from rover_sim.records.metrics_file import MetricsDocument

    run = MetricsDocument.from_json(document)
    fitted = [e for e in run.rms if e is not None]
    convergence = run.convergence
    unit = run.metres_per_unit
    options = ", ".join(f"{k} {v}" for k, v in run.strategy_options.items())
    lines = [
        f"{run.model} + {run.strategy} ({options}) on {run.terrain}, "
        f"{run.mode} mode, seed {run.seed}, {len(run.samples)} samples",
        f"  final RMS error over the grid:  {fitted[-1]:.4f}"
        if fitted
        else "  no model fit (too few samples)",
    ]
    if convergence.converged and convergence.index is not None:
        lines.append(
            f"  converged (2% settling) at sample {convergence.index + 1}, RMS {convergence.rms:.4f}, "
            f"after {convergence.grid_distance_m:.1f} m"
        )
    else:
        lines.append("  not converged (the error had not settled in a 2% band)")
    lines.append(
        f"  grid distance (planned cells): {run.grid_distance_m[-1]:.1f} m "
        f"({run.grid_distance_m[-1] / unit:.2f} paper units)"
    )
    physics = run.physics
    if physics is not None:
        failed = {k: v for k, v in physics.failed_legs.items() if v}
        lines += [
            f"  physical distance (driven):    {physics.physical_distance_m[-1]:.1f} m, "
            f"wheel odometry {physics.wheel_distance_m[-1]:.1f} m",
            f"  on {physics.soil}, driving straight: driving slip "
            + _percent(physics.driving_slip)
            + ", skid braking downhill "
            + _percent(physics.skid)
            + (
                ", sinkage not measured"
                if physics.sinkage_mean_m is None or physics.sinkage_max_m is None
                else f", sinkage {1000 * physics.sinkage_mean_m:.1f} mm mean, {1000 * physics.sinkage_max_m:.1f} mm max"
            ),
            f"  drive time {physics.drive_time_s[-1] / 60:.1f} min simulated, motors' mechanical work "
            f"{physics.energy_j[-1]:.0f} J, max tilt {physics.max_tilt_deg:.1f}°",
            f"  waypoints reached:             {100 * physics.waypoints_reached:.0f} %"
            + (f" (failed legs: {failed})" if failed else ""),
        ]
        spent = run.spent
        if spent is not None:
            terms = spent.energy_terms_j
            parts = ", ".join(
                f"{name.removesuffix('_j')} {getattr(terms, name)[-1] / 1000:.3g}"
                for name in ENERGY_TERMS
            ) if run.samples else ""  # fmt: skip
            lines.append(
                f"  battery drawn: {spent.battery_energy_j / 1000:.4g} kJ ({parts} kJ: the drive motors "
                f"through their efficiency, the hotel load all the while, measurements, computing and failed legs' "
                f"recovery), mission "
                f"time {spent.mission_time_s / 3600:.2f} h"
            )
    if run.ended_by == "tip_over":
        lines.append(f"  ended by a tip-over (--tip-over-ends-run) after {len(run.samples)} samples")
    elif run.ended_by != "samples":
        key, unit = BUDGET_KEYS[run.ended_by]
        limit = f"{getattr(run.budget, key):g} {unit}"
        lines.append(f"  ended by the {run.ended_by} budget ({limit}) after {len(run.samples)} samples")
    if run.min_location_error_m is not None:
        lines.append(f"  predicted minimum is off by:   {run.min_location_error_m:.1f} m")
    seconds = [s for s in run.fit_seconds if s is not None]
    if seconds:
        lines.append(f"  model fit time:                {sum(seconds) / len(seconds):.3f} s per sample")
    lines.append(f"  results: {out / 'metrics.json'}")
    extras = [
        ("video", "video.mp4"),
        ("log (opens in Foxglove)", "run.mcap"),
        ("figures", "maps.png"),
        ("ROS 2 bag (--ros2)", "ros2"),
    ]
    for label, name in extras:
        if (out / name).exists():
            figures = "maps,curves,trajectory" + "".join(
                f",{name}" for name in ("legs", "energy") if (out / f"{name}.png").exists()
            )
            shown = out / name if name != "maps.png" else f"{out}/{{{figures}}}.png"
            lines.append(f"  {label}: {shown}")
    return "\n".join(lines)


def _percent(fraction: float | None) -> str:
    """A fraction as a signed percentage for the summary; "n/a" where it was not measured."""
    return "n/a" if fraction is None else f"{100 * fraction:+.1f} %"


def _demo(args: argparse.Namespace) -> int:
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import ProgressBar, execute

    if args.out:
        out = Path(args.out)
    else:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"demo-{stamp}"
        suffix = 1
        while out.exists():
            suffix += 1
            out = Path("runs") / f"demo-{stamp}-{suffix}"
    config = RunConfig(
        terrain="parabola",
        model="gp",
        strategy="active",
        horizon="local",
        samples=DEMO_SAMPLES,
        mode="physics",
        render=not args.no_render,
    )
    print(
        "rover-sim demo: a six-wheeled rover explores a 40 m parabola-shaped field in MuJoCo. A Gaussian process\n"
        "models what it has measured; the rover drives one grid cell (2 m) at a time toward the place the model\n"
        "is least sure of within its local horizon, stops, measures, and refits.\n",
        flush=True,
    )
    document = execute(
        config, out, overwrite=args.overwrite, callbacks=[] if args.quiet else [ProgressBar("demo")]
    )
    print(_summary(document, out))
    return 0


def _list(args: argparse.Namespace) -> int:
    from rover_sim.registry import KINDS
    from rover_sim.runs.options import run_options

    plural = {
        "terrain": "terrains",
        "model": "models",
        "strategy": "strategies",
        "rover": "rovers",
        "soil": "soils",
    }
    for kind, registry in KINDS.items():
        plugins = registry.plugins()
        print(f"{plural[kind]}:")
        width = max(map(len, plugins))
        for name, plugin in plugins.items():
            print(f"  {name:<{width}}  {plugin.description}")
            if kind == "soil":
                source = _soil_source(plugin)
                if source:
                    print(f"  {'':<{width}}  source: {source}")
    print("terrain from files: --dem DEM.tif [--science FIELD.tif]")
    print(
        "plugins: any KIND also takes package.module:NAME or path/to/file.py:NAME; installed packages add "
        "names through the entry-point groups " + ", ".join(r.group for r in KINDS.values())
    )
    print(
        f"check a plugin: rover-sim check KIND SPEC; run options ({len(run_options())}): rover-sim run --help"
    )
    return 0


def _soil_source(plugin: Any) -> str:
    """Where a soil's values come from (its ``source``), or "" (the rigid contact, a plugin
    that says nothing, or one that does not load: `rover-sim check soil` says why)."""
    from rover_sim.errors import USER_ERRORS

    try:
        soil = plugin.load("soil")
    except USER_ERRORS:
        return ""
    return str(getattr(soil, "source", "") or "")


def _numerics(args: argparse.Namespace) -> int:
    from models.numerics import describe_machine

    described = describe_machine()
    if args.json:
        print(json.dumps(described, indent=1))
        return 0
    for key, value in described.items():
        shown = " ".join(value) if isinstance(value, list) else value
        print(f"{key:>18}: {shown}")
    return 0


def _list_of(text: str, what: str) -> list[str]:
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise UserError(f"--{what} needs a comma-separated list, got {text!r}")
    return items


def _compare(args: argparse.Namespace) -> int:
    from rover_sim.runs.compare import compare

    seeds = []
    for text in _list_of(args.seeds, "seeds"):
        if not text.isdigit():
            raise UserError(f"--seeds takes whole numbers >= 0, got {text!r}")
        seeds.append(int(text))
    out = Path(args.out)
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    config = _config(args)
    config = dataclasses.replace(config, render=args.render)
    try:
        _, table, outcome = compare(
            config,
            strategies=_list_of(args.strategies, "strategies"),
            models=_list_of(args.models, "models"),
            seeds=seeds,
            out=out,
            overwrite=args.overwrite,
            quiet=args.quiet,
            workers=args.workers,
        )
    except KeyboardInterrupt:
        print(
            f"rover-sim: comparison interrupted; finished trials are in {out / 'trials'}; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    print(table)
    failed = outcome["failed"] + outcome["earlier_failed"]
    if failed:
        print(f"{len(failed)} trials failed (see {out / 'trials'}/*.failed.json): {', '.join(failed)}")
    print(f"comparison: {out / 'comparison.md'}, {out / 'comparison.png'}; trials: {out / 'trials'}")
    return 1 if failed else 0


def _campaign(args: argparse.Namespace) -> int:
    from rover_sim.runs.campaign import campaign_table, load_campaign, run_campaign, select

    trials = select(load_campaign(args.config), args.only or [])
    out = Path(args.out)
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be >= 1, got {args.workers}")
    if args.lockstep < 1:
        raise UserError(f"--lockstep must be >= 1 (trials per group; 1 runs each alone), got {args.lockstep}")
    try:
        outcome = run_campaign(
            trials,
            out,
            workers=args.workers,
            backend=args.backend,
            ray_address=args.ray_address,
            progress=not args.quiet,
            lockstep=args.lockstep,
        )
    except KeyboardInterrupt:
        print(
            f"rover-sim: campaign interrupted; finished trials are in {out / 'trials'}; "
            "run the same command again to resume",
            file=sys.stderr,
        )
        return 130
    print(
        f"{len(trials)} trials: {len(outcome['finished'])} run now, {len(outcome['skipped'])} already finished, "
        f"{len(outcome['failed'])} failed now, {len(outcome['earlier_failed'])} failed earlier "
        f"(see {out / 'trials'}/*.failed.json)"
    )
    print(campaign_table(trials, out))
    return 0 if not outcome["failed"] else 1


def _report(args: argparse.Namespace) -> int:
    from rover_sim.records.report import write_report

    if not (Path(args.run_dir) / "run.mcap").exists() and Path(args.run_dir).is_dir():
        from rover_sim.records.campaign_report import write_campaign_report

        written = write_campaign_report(args.run_dir)
        print(written["summary_md"].read_text().split("\n## Figures")[0].rstrip())
        for path in [
            written["summary_md"],
            written["summary_csv"],
            written["trials_csv"],
            *written["figures"],
        ]:
            print(f"  wrote {path}")
        return 0
    out, log, document = write_report(args.run_dir)
    total = log.total_samples
    if log.complete:
        print(f"run.mcap is complete: {log.samples_read} of {total} samples")
    else:
        last = log.samples_read - 1
        print(
            f"run.mcap is incomplete: the log ends after sample {last} ({log.samples_read} of {total} samples read); "
            "the run was stopped early"
        )
    print(_summary(document, out))
    for name in sorted(p.name for p in out.iterdir()):
        print(f"  wrote {out / name}")
    return 0


def _terrain_export(args: argparse.Namespace) -> int:
    from rover_sim.registry import make_terrain
    from rover_sim.runs.options import parse_key_values
    from terrains.mesh import EXPORT_FORMATS, export_terrain

    formats = ("geotiff", *EXPORT_FORMATS)
    if args.format not in formats:
        raise UserError(f"unknown format {args.format!r}; expected one of {', '.join(formats)}")
    terrain = make_terrain(args.name, **parse_key_values(args.terrain_option))
    if args.format != "geotiff":
        path = Path(args.out)
        if path.suffix.lstrip(".") != args.format:
            path = path / f"{terrain.name}.{args.format}" if path.is_dir() or not path.suffix else path
        if path.exists() and not args.overwrite:
            raise UserError(f"{str(path)!r} exists; pass --overwrite or choose another --out")
        path.parent.mkdir(parents=True, exist_ok=True)
        export_terrain(terrain, path, args.format)
        print(f"wrote {path} (vertex colours from the {terrain.field_name})")
        return 0
    from terrains.geotiff import write_raster_pair
    from terrains.lunar import FIELD_NAME as LUNAR_FIELD

    out = Path(args.out)
    names = (f"{terrain.name}_dem.tif", f"{terrain.name}_science.tif")
    existing = [str(out / n) for n in names if (out / n).exists()]
    if existing and not args.overwrite:
        raise UserError(f"{existing[0]!r} exists; pass --overwrite or choose another --out")
    # Lunar terrains keep the original files' conventions (int16 half-metre DEM).
    original = terrain.field_name == LUNAR_FIELD
    dx, dy = terrain.origin_world_m
    dem, science = write_raster_pair(
        out,
        terrain.elevation.shifted(dx, dy),
        terrain.science.shifted(dx, dy),
        dem_name=names[0],
        science_name=names[1],
        original_conventions=original,
        # The Moon's map projection where the terrain is a map of it; a shrunk or analytic
        # terrain is no map, so its rasters carry none.
        projection=terrain.projection,
    )
    where = "" if terrain.projection is None else f" ({terrain.projection.name})"
    print(f"wrote {dem}\nwrote {science}{where}")
    swath = terrain.grid_spacing_m * (terrain.grid_shape[0] - 1)
    # The read-back is a grid run: in physics the rover would drive every leg of the grid,
    # which for the 3 km swath at true scale takes most of an hour.
    print(
        f"{terrain.default_samples} samples {terrain.grid_spacing_m:g} m apart on a {swath:g} m grid: "
        "grid mode reads them back in seconds; without --mode grid the rover drives every leg in "
        "physics (a swath kilometres wide: most of an hour on 2 cores)"
    )
    print(
        f"read them back: rover-sim run --mode grid --dem {dem} --science {science} "
        f"--swath-m {swath:g} --spacing-m {terrain.grid_spacing_m:g} --out DIR"
    )
    return 0


def _replay(args: argparse.Namespace) -> int:
    from rover_sim.records.live import LiveAddress, replay

    address = LiveAddress.parse(args.live)
    wait = None if args.no_wait else args.wait
    replay(Path(args.source), address, speed=args.speed, wait_for_client_s=wait)
    return 0


def _export_ros2(args: argparse.Namespace) -> int:
    from rover_sim.records.ros2 import ROS_DISTRO, export_ros2

    exported = export_ros2(args.run_dir, args.out, overwrite=args.overwrite)
    counts = exported.message_counts
    if not exported.complete:
        stop = f"; reading stopped at: {exported.note.rstrip(': ')}" if exported.note else ""
        print(
            f"rover-sim: note: run.mcap is incomplete (the run was stopped early): the bag holds its "
            f"{exported.samples_read} of {exported.total_samples if exported.total_samples is not None else '?'} "
            f"samples{stop}",
            file=sys.stderr,
        )
    if exported.skipped_topics:
        print(
            f"rover-sim: note: left out the log's {', '.join(exported.skipped_topics)}, which this "
            "version of the export does not know",
            file=sys.stderr,
        )
    print(
        f"wrote {exported.bag_dir}: {sum(counts.values())} messages on {len(counts)} topics "
        f"(ROS 2 {ROS_DISTRO.capitalize()} bag, MCAP storage, CDR); see it with: ros2 bag info {exported.bag_dir}"
    )
    return 0


def _check(args: argparse.Namespace) -> int:
    from rover_sim.runs.options import parse_key_values
    from rover_sim.testing import check_plugin

    problems = check_plugin(args.kind, args.spec, parse_key_values(args.option))
    for problem in problems:
        print(f"{args.kind} {args.spec}: {problem}")
    if problems:
        print(
            f"{len(problems)} problem{'s' if len(problems) > 1 else ''}: {args.kind} {args.spec!r} breaks the contract"
        )
        return 1
    print(f"ok: {args.kind} {args.spec!r} passes the {args.kind} contract checks")
    return 0


def _grid_view(run: str | None) -> dict[str, Any]:
    """The planning grid's extent and centre (`foxglove_layout`'s) from a run folder's
    ``prediction.npz``; nothing without a run."""
    if run is None:
        return {}
    import numpy as np

    prediction = Path(run) / "prediction.npz"
    if not prediction.is_file():
        raise UserError(f"--run {run!r} is not a run folder: it has no prediction.npz")
    try:
        with np.load(prediction) as arrays:
            xy = np.asarray(arrays["grid_xy_m"], dtype=np.float64)
    except (OSError, ValueError, KeyError) as error:
        raise UserError(f"cannot read the planning grid from {str(prediction)!r}: {error}") from None
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) == 0 or not np.all(np.isfinite(xy)):
        raise UserError(f"{str(prediction)!r} holds no planning grid (grid_xy_m of shape (m, 2))")
    low, high = xy.min(axis=0), xy.max(axis=0)
    return {"extent_m": max(float(np.max(high - low)), 1.0), "centre_xy_m": ((low + high) / 2).tolist()}


def _foxglove_layout(args: argparse.Namespace) -> int:
    from rover_sim.files import write_json_atomic
    from rover_sim.records.layout import foxglove_layout

    path = Path(args.out)
    try:
        blocker = next((p for p in path.parents if p.exists() and not p.is_dir()), None)
        if blocker is not None:
            raise UserError(f"cannot write {str(path)!r}: {str(blocker)!r} is a file, not a folder")
        if path.is_dir():
            raise UserError(
                f"{str(path)!r} is a folder; --out takes the file to write, e.g. {path / 'layout.json'}"
            )
        if path.exists() and not args.overwrite:
            raise UserError(f"{str(path)!r} exists; pass --overwrite or choose another --out")
        write_json_atomic(path, foxglove_layout(**_grid_view(args.run)))
    except OSError as error:
        if error.errno in _STORAGE_ERRORS:
            raise  # full, read-only, forbidden: reported by main, as for every command
        # A name too long, a folder that cannot be made, ...: the path itself is wrong.
        raise UserError(f"cannot write {str(path)!r}: {error.strerror or error}") from None
    print(
        f"wrote {path}; in Foxglove, open a run.mcap, then Layouts menu > Import from file... and choose it"
    )
    return 0


#: Run options that ``rover-sim suggest`` does not take: it plans on a DEM (not a named
#: terrain), in grid mode, and writes no video; the physics options are never in play.
SUGGEST_EXCLUDED = ("terrain", "mode", "render", "view", "frame_rate_hz", "world_scale")


def _add_suggest(commands: Any) -> None:
    from rover_sim.runs.options import add_flags, run_options

    suggest = commands.add_parser(
        "suggest",
        help="the learner on field data: from measurements so far, a DEM and the rover's position, "
        "the next waypoints (GeoJSON), the model's mean and variance (GeoTIFFs) and a map",
    )
    given = suggest.add_argument_group("measurements")
    given.add_argument(
        "--measurements",
        required=True,
        metavar="CSV",
        help="measurements so far, in the order taken: a header x,y,value (metres in the DEM's CRS) or "
        "lon,lat,value (degrees), then one row per measurement",
    )
    given.add_argument(
        "--at",
        required=True,
        metavar="X,Y",
        help="where the rover is now, in the CSV's coordinates (X,Y metres, or LON,LAT degrees)",
    )
    given.add_argument(
        "--next", type=int, default=1, metavar="N", help="how many waypoints to propose (default 1)"
    )
    given.add_argument(
        "--strict",
        action="store_true",
        help="any rejected row is an error (default: recorded in suggest.json)",
    )
    physics = tuple(o.name for o in run_options() if o.spec.physics_only)
    add_flags(suggest, exclude=(*SUGGEST_EXCLUDED, *physics))
    output = suggest.add_argument_group("output")
    output.add_argument("--out", required=True, metavar="DIR", help="folder to write (must be empty or new)")
    output.add_argument("--overwrite", action="store_true", help="write into a non-empty --out")
    suggest.set_defaults(handler=_suggest)


def _suggest(args: argparse.Namespace) -> int:
    from rover_sim.runs.run import load_terrain
    from rover_sim.runs.suggest import (
        parse_position,
        prepare_suggest_dir,
        read_measurements,
        suggest,
        write_suggestions,
    )

    config = _config(args)
    if not config.dem:
        raise UserError(
            "suggest plans on a DEM: give --dem DEM.tif (and --science FIELD.tif if the field is not the elevation)"
        )
    config = dataclasses.replace(config, mode="grid")
    config.validate()
    out = Path(args.out)
    prepare_suggest_dir(out, overwrite=args.overwrite, check_only=True)  # refuse before the work
    terrain = load_terrain(config)
    table = read_measurements(args.measurements, terrain)
    if table.rejected and args.strict:
        first = table.rejected[0]
        raise UserError(
            f"{args.measurements}: {len(table.rejected)} rows rejected (--strict), the first row {first.row}: {first.reason}"
        )
    at = parse_position(args.at, table.coordinates, terrain)
    result = suggest(config, table, at, terrain=terrain, next_n=args.next)
    written = write_suggestions(result, out, overwrite=args.overwrite)
    if table.rejected:
        print(
            f"rover-sim: warning: {len(table.rejected)} of {len(table.rejected) + len(table.accepted)} rows rejected "
            f"(reasons in {out / 'suggest.json'}); the first, row {table.rejected[0].row}: {table.rejected[0].reason}",
            file=sys.stderr,
        )
    if result.stopped:
        print(f"rover-sim: warning: {result.stopped}", file=sys.stderr)
    print(
        f"{config.model} + {config.strategy}: {len(result.suggestions)} suggestions after {len(table.accepted)} measurements"
    )
    for item in result.suggestions:
        predicted = "" if item.mean is None else f", mean {item.mean:.4g}, variance {item.variance:.3g}"
        print(
            f"  {item.order}. x {item.xy_map_m[0]:.6g}, y {item.xy_map_m[1]:.6g} (cell {item.cell[0]}, {item.cell[1]}){predicted}"
        )
    for path in written:
        print(f"  wrote {path}")
    return 0


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="rover-sim",
        description="Simulate a planetary rover that explores a science field with active learning.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    listing = commands.add_parser("list", help="list terrains, models and strategies")
    listing.set_defaults(handler=_list)
    numerics = commands.add_parser(
        "numerics", help="where this runs: CPU, vector extensions, torch's BLAS and the numerical mode"
    )
    numerics.add_argument("--json", action="store_true", help="as a JSON object")
    numerics.set_defaults(handler=_numerics)
    run = commands.add_parser("run", help="run one exploration episode into --out DIR")
    _add_run_options(run)
    run.add_argument(
        "--out", required=True, metavar="DIR", help="run folder to write (metrics.json, prediction.npz)"
    )
    run.set_defaults(handler=_run)
    demo = commands.add_parser("demo", help="a short run on the parabola, written under runs/")
    demo.add_argument("--out", metavar="DIR", help="run folder (default: a new folder under runs/)")
    demo.add_argument("--overwrite", action="store_true")
    demo.add_argument("--quiet", action="store_true")
    demo.add_argument("--no-render", action="store_true", help="no video, no figures")
    demo.set_defaults(handler=_demo)
    comparison = commands.add_parser(
        "compare", help="run several strategies (and models, seeds) on the same terrain, starts and noise"
    )
    comparison.add_argument(
        "--strategies", required=True, help="comma-separated: names, module:Class, file.py:Class"
    )
    comparison.add_argument("--models", default="gp", help="comma-separated model names (default gp)")
    comparison.add_argument("--seeds", default="0", help="comma-separated seeds (default 0)")
    _add_run_options(comparison, single=False)
    comparison.add_argument(
        "--render",
        action="store_true",
        help="give every trial its video, camera images and figures (off: rendered physics trials take long)",
    )
    comparison.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    comparison.add_argument("--out", required=True, metavar="DIR")
    comparison.set_defaults(handler=_compare)
    campaign = commands.add_parser(
        "campaign", help="run a TOML campaign of trials in worker processes, resumably"
    )
    campaign.add_argument("config", metavar="CONFIG.toml")
    campaign.add_argument("--out", required=True, metavar="DIR")
    campaign.add_argument("--workers", type=int, help="worker processes (default: one per core)")
    campaign.add_argument(
        "--backend", choices=("local", "ray"), default="local", help="local worker processes (default) or Ray"
    )
    campaign.add_argument(
        "--ray-address",
        metavar="ADDR",
        help="Ray cluster to use (default: $RAY_ADDRESS, else the local head)",
    )
    campaign.add_argument(
        "--only",
        action="append",
        metavar="KEY=V1,V2",
        help="run a subset: KEY is terrains, models, strategies (their labels) or seeds; repeatable",
    )
    campaign.add_argument(
        "--lockstep",
        type=int,
        default=8,  # = rover_sim.runs.campaign.DEFAULT_LOCKSTEP, which is imported only when a campaign runs
        metavar="N",
        help="train up to N trials' BNNs side by side in one worker, each exactly as alone "
        "(default 8; 1 runs every trial alone)",
    )
    campaign.add_argument("--quiet", action="store_true", help="no progress bar")
    campaign.set_defaults(handler=_campaign)
    report = commands.add_parser(
        "report",
        help="a run's metrics and figures from its run.mcap, or a campaign's Figures 8-13 and tables",
    )
    report.add_argument(
        "run_dir",
        metavar="DIR",
        help="a run folder (`rover-sim run`), or a campaign's or comparison's --out folder",
    )
    report.set_defaults(handler=_report)
    replaying = commands.add_parser(
        "replay",
        help="stream a recorded run (finished or cut short) live, as `run --live` does, at a chosen pace",
    )
    replaying.add_argument("source", metavar="RUN_DIR|run.mcap", help="a run folder, or its run.mcap")
    replaying.add_argument(
        "--live",
        required=True,
        metavar="[HOST:]PORT",
        help="where to serve it (host 127.0.0.1 unless given; port 0: any free one)",
    )
    replaying.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="X",
        help="X times the recorded pace of the simulated clock (default 1; 0: as fast as possible)",
    )
    replaying.add_argument(
        "--wait",
        type=float,
        default=60.0,
        metavar="S",
        help="wait up to S seconds for a client to subscribe before starting (default 60)",
    )
    replaying.add_argument("--no-wait", action="store_true", help="start at once, whoever is connected")
    replaying.set_defaults(handler=_replay)
    check = commands.add_parser(
        "check", help="run a terrain, model, strategy or rover plugin through the contract checks"
    )
    check.add_argument("kind", metavar="KIND", help="terrain, model, strategy or rover")
    check.add_argument(
        "spec", metavar="SPEC", help="a registered name, package.module:NAME or path/to/file.py:NAME"
    )
    check.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="an option to build it with (repeatable)",
    )
    check.set_defaults(handler=_check)
    terrain = commands.add_parser("terrain", help="terrain tools")
    terrain_commands = terrain.add_subparsers(dest="terrain_command", required=True, metavar="COMMAND")
    export = terrain_commands.add_parser(
        "export", help="write a terrain as a mesh (glb, ply, stl) or as GeoTIFFs"
    )
    export.add_argument("name", help="terrain name (see `rover-sim list`)")
    export.add_argument(
        "--format",
        default="geotiff",
        help="glb, ply or stl (a mesh coloured by the science field) or geotiff",
    )
    export.add_argument("--out", required=True, metavar="FILE|DIR", help="mesh file, or folder for GeoTIFFs")
    export.add_argument("--terrain-option", action="append", default=[], metavar="KEY=VALUE")
    export.add_argument("--overwrite", action="store_true")
    export.set_defaults(handler=_terrain_export)
    exporting = commands.add_parser("export", help="write a run's log in another format (a ROS 2 bag)")
    formats = exporting.add_subparsers(dest="export_format", required=True, metavar="FORMAT")
    ros2 = formats.add_parser(
        "ros2",
        help="a run's run.mcap as a ROS 2 bag (Jazzy; MCAP storage, CDR, standard message types; docs/ros2.md)",
    )
    ros2.add_argument("run_dir", metavar="RUN_DIR", help="a run folder (`rover-sim run --out`) with run.mcap")
    ros2.add_argument("--out", metavar="BAG_DIR", help="the bag folder to write (default: RUN_DIR/ros2)")
    ros2.add_argument("--overwrite", action="store_true", help="replace an earlier bag in BAG_DIR")
    ros2.set_defaults(handler=_export_ros2)
    layout = commands.add_parser(
        "foxglove-layout",
        help="write a Foxglove layout for run logs: 3D scene, both cameras, model mean, learning and leg plots",
    )
    layout.add_argument("--out", required=True, metavar="FILE", help="layout file to write, e.g. layout.json")
    layout.add_argument("--overwrite", action="store_true", help="replace FILE if it exists")
    layout.add_argument(
        "--run", metavar="DIR", help="a run folder: the top-down view fits its planning grid (default: 40 m)"
    )
    layout.set_defaults(handler=_foxglove_layout)
    _add_suggest(commands)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit status (0 ok, 2 bad input, 130 interrupted)."""
    args = _parser().parse_args(argv)
    from models.numerics import setting_error

    if (error := setting_error()) is not None:
        print(f"rover-sim: error: {error}", file=sys.stderr)
        return 2
    _stop_on_sigterm()
    try:
        return int(args.handler(args))
    except USER_ERRORS as error:
        print(f"rover-sim: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("rover-sim: interrupted", file=sys.stderr)
        return 130
    except OSError as error:
        if error.errno not in _STORAGE_ERRORS:
            raise
        target = error.filename or getattr(args, "out", None)
        where = f" to {target}" if target else ""
        print(
            f"rover-sim: error: cannot write{where}: {error.strerror or error}; files finished earlier are intact "
            "(every file is written to a temporary name and renamed when complete)",
            file=sys.stderr,
        )
        return 1


#: Errors of the storage rather than of the program: full, read-only, forbidden, over quota.
_STORAGE_ERRORS = {errno.ENOSPC, errno.EROFS, errno.EACCES, errno.EPERM, errno.EDQUOT, errno.EFBIG}


def _stop_on_sigterm() -> None:
    """Treat SIGTERM (``kill``, a batch scheduler) like Ctrl-C: the same clean stop."""
    import signal
    import threading

    def interrupt(signum, frame):  # type: ignore[no-untyped-def]
        raise KeyboardInterrupt

    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, interrupt)


if __name__ == "__main__":
    sys.exit(main())
