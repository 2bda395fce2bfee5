#!/usr/bin/env python3
"""Speed benchmark: the paper-faithful reference against our default, in one process.

Rows (each: reference time, ours, and the ratio reference / ours):

- ``gp``: one step of a run at 220 samples, fit + predict on the 21×21 grid: the paper's
  GPyTorch loop (Adam, lr 0.1, 100 iterations, from scratch) against the default L-BFGS
  fit, warm-started along a growing data set as in a run (the timed steps include its
  periodic cold restart). Parabola and Townsend, 3 seeds, with the loss (negative
  marginal log likelihood / n) and the grid RMS of both.
- ``bnn``: one step of the paper's schedule at 220 samples (10,000 Adam iterations and
  1,000 MC-dropout passes on the grid): an eager torch loop as the paper's code runs it
  (``nn.Sequential`` with ``nn.Dropout``, autograd, ``torch.optim.Adam``) against the
  default model, same architecture, iterations and data, 10 seeds, with the grid RMS of
  both and whether a two-sample test can tell them apart (``quality_ok``); then the
  same step in the exact numerical mode (the default) against the fast one, alone (3
  seeds) and per network of a lockstep group, each in a fresh process: what the same bits
  on every machine cost.
- ``physics``: simulated seconds (the reference is real time) per wall second of the
  default rover on the parabola, without and with rendering at the default frame rate.
- ``campaign``: the paper's grid-mode campaign (180 trials, full BNN schedule) on 2
  workers, estimated from per-step times measured here (see `campaign_estimate`).
- ``terrain``: wall time to build the generated lunar-6km crater, against 10 s.
- ``environment``: the RL environment's grid steps per second at 60 samples on the
  random-field family, with the GP's hyperparameters optimised at every sample and every
  5th and 10th (the fast step between), against the 300 steps/s target, with the paper's
  learner's final RMS at each setting (`bench_environment`).
- ``memory``: peak resident memory of a physics run on lunar-6km at true scale (in a
  fresh process; a run of a few samples, since memory does not grow with the sample count
  beyond the logs), against the 2 GiB target.
- ``dem window``: peak resident memory of building a terrain from a 3 km swath of a
  20,000 × 20,000 float32 DEM (5 m pixels, deflate with the floating-point predictor,
  tiled, the Moon's south polar stereographic), written here with GDAL, centred with
  ``dem_center_xy_m`` (in a fresh process), against 1 GiB: the file's 1.5 GiB of pixels
  are never all in memory (`bench_dem_window`); and the same without a centre, where the
  paper's centre of the whole map is found block by block first.

    python scripts/bench.py                  # the full table (about 7 minutes on 2 cores)
    python scripts/bench.py --smoke          # a few seconds of each, for CI
    python scripts/bench.py --json bench.json
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

# Timings are per worker: one torch thread each, as campaign workers run on a 2-core
# machine (and as the BNN trains in both numerical modes).

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))

#: The paper's sample counts per environment, and grid cells (for the campaign estimate).
ENVIRONMENTS = {  # name: (samples, grid cells, how many of the six environments)
    "parabola": (220, 441, 2),  # noiseless and noisy
    "townsend": (220, 441, 2),
    "lunar-3km": (84, 169, 1),
    "lunar-6km": (312, 625, 1),
}
STRATEGIES, SEEDS, SEED_SAMPLES = 5, 3, 10


def _grid(half: float) -> np.ndarray:
    axis = np.linspace(-half, half, 21)
    return np.stack(np.meshgrid(axis, axis), axis=-1).reshape(-1, 2)


def _field(name: str) -> tuple[np.ndarray, np.ndarray]:
    """The 21×21 grid in paper units and the true field on it."""
    if name == "parabola":
        cells = _grid(1.0)
        return cells, (cells**2).sum(axis=1)
    cells = _grid(1.75)
    x1, x2 = cells[:, 0], cells[:, 1]
    return cells, -(np.cos((x1 - 0.1) * x2) ** 2) - x1 * np.sin(3 * x1 + x2)


def _rms(mean: np.ndarray, truth: np.ndarray) -> float:
    return float(np.sqrt(np.mean((mean - truth) ** 2)))


def _samples(cells: np.ndarray, truth: np.ndarray, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    order = np.random.default_rng(seed).permutation(len(cells))[:n]
    return cells[order], truth[order]


def bench_gp(surface: str, seeds: int, steps: int) -> dict[str, Any]:
    from models.gp import GPModel

    cells, truth = _field(surface)
    reference_s, ours_s, losses, rms = [], [], {"reference": [], "ours": []}, {"reference": [], "ours": []}
    for seed in range(seeds):
        X, y = _samples(cells, truth, 220, seed)
        ours = GPModel()
        for n in range(200, 220 - steps + 1):  # the run so far: warm state as at step 220
            ours.fit(X[:n], y[:n])
        started = time.perf_counter()
        for n in range(221 - steps, 221):
            ours.fit(X[:n], y[:n])
            mean, _ = ours.predict(cells)
        ours_s.append((time.perf_counter() - started) / steps)
        reference = GPModel(optimizer="adam")
        started = time.perf_counter()
        for n in range(221 - steps, 221):
            reference.fit(X[:n], y[:n])
            reference_mean, _ = reference.predict(cells)
        reference_s.append((time.perf_counter() - started) / steps)
        losses["ours"].append(ours.last_loss)
        losses["reference"].append(reference.last_loss)
        rms["ours"].append(_rms(mean, truth))
        rms["reference"].append(_rms(reference_mean, truth))
    row = _row(f"gp, {surface}, fit + predict at 220 samples", reference_s, ours_s)
    row.update(
        reference_nll=float(np.mean(losses["reference"])), ours_nll=float(np.mean(losses["ours"])),
        reference_rms=float(np.mean(rms["reference"])), ours_rms=float(np.mean(rms["ours"])),
        quality_ok=all(o <= r + 1e-9 for o, r in zip(losses["ours"], losses["reference"], strict=True))
        and all(o <= r * 1.05 for o, r in zip(rms["ours"], rms["reference"], strict=True)),
    )  # fmt: skip
    return row


def reference_bnn_step(
    X: np.ndarray, y: np.ndarray, cells: np.ndarray, iterations: int, passes: int, seed: int
):
    """The paper's BNN step as plain eager torch: autograd, torch.optim.Adam, nn.Dropout."""
    import torch
    from torch import nn

    torch.manual_seed(seed)
    layers: list[nn.Module] = []
    sizes = (2, 50, 50, 50)
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(fan_in, fan_out), nn.Sigmoid(), nn.Dropout(0.01)]
    layers.append(nn.Linear(50, 1))
    network = nn.Sequential(*layers)
    weights = [m.weight for m in network if isinstance(m, nn.Linear)]
    for m in network:
        if isinstance(m, nn.Linear):
            nn.init.xavier_uniform_(m.weight)
            nn.init.zeros_(m.bias)
    optimizer = torch.optim.Adam(network.parameters(), lr=1e-3)
    x = torch.from_numpy(X).float()
    target = torch.from_numpy(y).float().unsqueeze(1)
    network.train()
    for _ in range(iterations):
        optimizer.zero_grad()
        loss = nn.functional.mse_loss(network(x), target) + 1e-5 * sum((w**2).sum() for w in weights)
        loss.backward()
        optimizer.step()
    grid = torch.from_numpy(cells).float()
    with torch.no_grad():  # MC dropout: dropout stays on
        outputs = torch.stack([network(grid).squeeze(1) for _ in range(passes)])
    return outputs.mean(0).double().numpy(), outputs.var(0, unbiased=False).double().numpy()


def bench_bnn(seeds: int, iterations: int, passes: int) -> tuple[dict[str, Any], list[np.ndarray]]:
    """One BNN step on one thread, reference against ours, and whether their RMS differ.
    Returns the row and our predictive means, one per seed."""
    from models.bnn import BNNModel

    cells, truth = _field("parabola")
    reference_s, ours_s, rms, means = [], [], {"reference": [], "ours": []}, []
    for seed in range(seeds):
        X, y = _samples(cells, truth, 220, seed)
        started = time.perf_counter()
        mean, _ = reference_bnn_step(X, y, cells, iterations, passes, seed)
        reference_s.append(time.perf_counter() - started)
        rms["reference"].append(_rms(mean, truth))
        model = BNNModel(seed=seed, iterations=iterations, mc_samples=passes)
        started = time.perf_counter()
        model.fit(X, y)
        mean, _ = model.predict(cells)
        ours_s.append(time.perf_counter() - started)
        rms["ours"].append(_rms(mean, truth))
        means.append(mean)
    row = _row(f"bnn, parabola, one step: {iterations} iterations + {passes} MC passes, 220 samples, "
               "1 thread", reference_s, ours_s)  # fmt: skip
    reference_rms, ours_rms = np.asarray(rms["reference"]), np.asarray(rms["ours"])
    # Indistinguishable: the means differ by less than two standard errors of their
    # difference (a two-sample test at about the 5 % level; sample variances, ddof 1).
    if seeds > 1:
        variances = reference_rms.var(ddof=1) + ours_rms.var(ddof=1)
        spread, error = math.sqrt(variances / 2), math.sqrt(variances / seeds)
        quality_ok = bool(abs(reference_rms.mean() - ours_rms.mean()) < 2 * error)
    else:
        spread, error, quality_ok = math.nan, math.nan, False
    row.update(
        seeds=seeds, reference_rms=float(reference_rms.mean()), ours_rms=float(ours_rms.mean()),
        rms_sd=float(spread), rms_difference_se=error, quality_ok=quality_ok,
    )  # fmt: skip
    return row, means


def bench_bnn_lockstep(
    lone: dict[str, Any], lone_means: list[np.ndarray], group: int, iterations: int, passes: int
) -> dict[str, Any]:
    """One step of ``group`` BNN trials trained in lockstep (as campaigns run them), per
    network, against the lone row's reference time; and whether each network's prediction
    is bitwise the one it gets alone (the lone row's seeds 0..group-1)."""
    import torch

    from models.bnn import BNNModel

    torch.set_num_threads(1)
    cells, truth = _field("parabola")
    data = [_samples(cells, truth, 220, seed) for seed in range(group)]
    models = [BNNModel(seed=seed, iterations=iterations, mc_samples=passes) for seed in range(group)]
    started = time.perf_counter()
    errors = BNNModel.fit_together(models, [X for X, _ in data], [y for _, y in data])
    means = [model.predict(cells)[0] for model in models]
    per_network = (time.perf_counter() - started) / group
    assert errors == [None] * group, errors
    same = [np.array_equal(mean, lone_mean) for mean, lone_mean in zip(means, lone_means, strict=False)]
    row = _row(f"bnn, parabola, one step per network, {group} trials in lockstep, 1 thread", [lone["reference_s"]],
               [per_network])  # fmt: skip
    row.update(group=group, lone_s=lone["ours_s"], gain_over_lone=lone["ours_s"] / per_network,
               bitwise_equal_to_lone=bool(same) and all(same), compared_seeds=len(same))  # fmt: skip
    return row


def _bnn_step_seconds(mode: str, seeds: int, iterations: int, passes: int, group: int = 1) -> list[float]:
    """Seconds of one BNN step (fit + grid prediction at 220 samples) per seed, in a fresh
    process in numerical mode `mode` (the mode is fixed per process), one torch thread;
    with `group` > 1, per network of that many trained in lockstep (seeds 0..group-1)."""
    code = (
        "import json, sys, time; sys.path.insert(0, 'scripts'); import torch; from bench import _field, _samples; "
        f"from models.bnn import BNNModel; torch.set_num_threads(1); cells, truth = _field('parabola'); "
        "seconds = []\n"
        f"for seed in range({seeds}):\n"
        f"    data = [_samples(cells, truth, 220, seed * {group} + k) for k in range({group})]\n"
        f"    models = [BNNModel(seed=seed * {group} + k, iterations={iterations}, mc_samples={passes}) "
        f"for k in range({group})]\n"
        "    started = time.perf_counter()\n"
        "    BNNModel.fit_together(models, [X for X, _ in data], [y for _, y in data])\n"
        "    [model.predict(cells) for model in models]\n"
        f"    seconds.append((time.perf_counter() - started) / {group})\n"
        "print(json.dumps(seconds))"
    )
    from models.numerics import environment_for

    result = subprocess.run(
        [sys.executable, "-c", code],
        capture_output=True,
        text=True,
        cwd=HERE.parent,
        env=environment_for(mode),
    )
    if result.returncode != 0:
        raise RuntimeError(f"the {mode}-mode BNN step failed: {result.stderr[-2000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def bench_numerical_modes(seeds: int, iterations: int, passes: int, group: int) -> list[dict[str, Any]]:
    """The BNN step in the exact numerical mode (the default: the same bits on every x86-64
    machine) against the fast one (the CPU's own kernels, the same bits on one machine):
    what exactness costs, alone and per network of a lockstep group as campaigns run them.
    Each in a fresh process (the mode is fixed per process); the BNN trains on one thread
    in both."""
    rows = []
    for label, size, count in (("alone", 1, seeds), (f"per network, {group} in lockstep", group, 1)):
        fast = _bnn_step_seconds("fast", count, iterations, passes, size)
        exact = _bnn_step_seconds("exact", count, iterations, passes, size)
        row = _row(
            f"bnn step {label}, numerical mode fast (reference) against exact ({iterations} iterations + "
            f"{passes} MC passes, 220 samples, {count * size} network{'s' if count * size > 1 else ''})",
            fast,
            exact,
        )
        row.update(mode_reference="fast", mode_ours="exact", group=size)
        rows.append(row)
    return rows


def _row(name: str, reference: list[float], ours: list[float]) -> dict[str, Any]:
    reference_s, ours_s = float(np.mean(reference)), float(np.mean(ours))
    return {"name": name, "reference_s": reference_s, "ours_s": ours_s, "ratio": reference_s / ours_s}


def bench_physics(legs: int) -> list[dict[str, Any]]:
    from bench_physics import realtime_factor

    from rover_sim.records.render import gl_backend_available

    rows = []
    renders = [False] + ([True] if gl_backend_available()[0] else [])
    for render in renders:
        measured = realtime_factor(legs if not render else max(1, legs // 3), render=render)
        rows.append({
            "name": measured["name"], "reference_s": measured["simulated_s"], "ours_s": measured["wall_s"],
            "ratio": measured["realtime_factor"], "realtime_factor": measured["realtime_factor"],
        })  # fmt: skip
    # The wheel-soil model on, no rendering, beside the rigid factor of this same run.
    measured = realtime_factor(legs, soil="lunar-regolith")
    rows.append({
        "name": measured["name"], "reference_s": measured["simulated_s"], "ours_s": measured["wall_s"],
        "ratio": measured["realtime_factor"], "realtime_factor": measured["realtime_factor"],
        "rigid_realtime_factor": rows[0]["realtime_factor"],
    })  # fmt: skip
    return rows


def _step_costs(
    model: str, n_values: list[int], iterations: int, passes: int, reference: bool, group: int = 1
) -> np.ndarray:
    """Seconds per step (fit + predict on 441 cells) at each n, for a linear fit in n; for
    the BNN with ``group`` > 1, per network of a group trained in lockstep."""
    from models.bnn import BNNModel
    from models.gp import GPModel

    cells, truth = _field("townsend")
    costs = []
    for n in n_values:
        X, y = _samples(cells, truth, n, 0)
        started = time.perf_counter()
        if model == "bnn" and reference:
            reference_bnn_step(X, y, cells, iterations, passes, 0)
        elif model == "bnn":
            networks = [
                BNNModel(seed=seed, iterations=iterations, mc_samples=passes) for seed in range(group)
            ]
            BNNModel.fit_together(networks, [X] * group, [y] * group)
            for network in networks:
                network.predict(cells)
        else:
            gp = GPModel(optimizer="adam" if reference else "lbfgs")
            if not reference:
                gp.fit(X[:-1], y[:-1])  # a warm step, as in a run
                started = time.perf_counter()
            gp.fit(X, y)
            gp.predict(cells)
        costs.append((time.perf_counter() - started) / (group if model == "bnn" and not reference else 1))
    return np.polyfit(n_values, costs, 1)  # seconds = slope * n + intercept


def _makespan(jobs: list[float], workers: int) -> float:
    """When the last of ``jobs`` (seconds, in submission order) ends, each taken by the
    first free worker, as a process pool takes them."""
    free = [0.0] * workers
    for seconds in jobs:
        free[free.index(min(free))] += seconds
    return max(free)


def campaign_estimate(iterations: int, passes: int, scale: float, overhead_s: float) -> dict[str, Any]:
    """The paper's campaign on 2 workers, from per-step costs measured at a few n.

    Each step's cost is modelled as linear in the sample count n (the network's batch;
    the GP's solves are small at these n), fitted to measured fit + predict times, plus a
    per-step overhead (strategy, metrics, log) measured from grid runs. The campaign's own
    trial list is cut into the lockstep groups it runs (`rover_sim.runs.campaign`); a group
    costs the sum over its steps n = 10..N of its networks' per-network cost in lockstep,
    and the groups go to two workers in order, each to the first one free. The reference
    runs every trial alone with the paper's loops. ``scale`` converts a shortened BNN
    schedule's measurement (smoke mode) back to the full 10,000 iterations, roughly (the
    MC passes are scaled with it).
    """
    from rover_sim.runs.campaign import DEFAULT_LOCKSTEP, load_campaign, lockstep_groups

    trials = load_campaign(HERE / "campaigns" / "paper.toml")
    samples = {label: count for label, (count, _, _) in ENVIRONMENTS.items()}
    n_values = [40, 130, 220]
    totals, workers, models_per_step = {}, 2, {}
    for label, reference in (("reference", True), ("ours", False)):
        lockstep = 1 if reference else DEFAULT_LOCKSTEP
        costs = {}
        for model in ("gp", "bnn"):
            group = DEFAULT_LOCKSTEP if model == "bnn" and not reference else 1
            slope, intercept = _step_costs(model, n_values, iterations, passes, reference, group)
            if model == "bnn":
                slope, intercept = slope * scale, intercept * scale
            costs[model] = (slope, intercept)
            models_per_step[f"{label}_{model}_step_s"] = f"{intercept:.3g} + {slope:.3g} * n"
        jobs = []
        for members in lockstep_groups(trials, lockstep):
            config = members[0].config
            slope, intercept = costs[config.model]
            n = np.arange(SEED_SAMPLES, samples[config.terrain] + 1)
            jobs.append(len(members) * float(np.sum(np.maximum(slope * n + intercept, 0) + overhead_s)))
        totals[label] = _makespan(jobs, workers)
    return {
        "name": f"campaign: the paper's 180 grid trials, full BNN schedule, {workers} workers, BNN trials "
                f"in lockstep groups of up to {DEFAULT_LOCKSTEP} (estimate)",
        "reference_s": totals["reference"], "ours_s": totals["ours"], "ratio": totals["reference"] / totals["ours"],
        "ours_hours": totals["ours"] / 3600.0, **models_per_step,
    }  # fmt: skip


def step_overhead() -> float:
    """Seconds per step outside the model in a grid run (strategy, metrics, MCAP log)."""
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import execute

    document = execute(RunConfig(terrain="parabola", mode="grid", samples=60, render=False), None)
    fits = [f for f in document["fit_seconds"] if f is not None]
    predicts = [p for p in document.get("predict_seconds", []) if p is not None]
    return max(0.0, (document["wall_seconds"] - sum(fits) - sum(predicts)) / len(document["samples"]))


def bench_memory(samples: int, seed_samples: int) -> dict[str, Any]:
    code = (
        "import resource, sys; from rover_sim.runs.options import RunConfig; from rover_sim.runs.run import execute; "
        f"execute(RunConfig(terrain='lunar-6km', samples={samples}, seed_samples={seed_samples}, render=False), None); "
        "print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=HERE.parent)
    if result.returncode != 0:
        raise RuntimeError(f"the memory run failed: {result.stderr[-2000:]}")
    peak_mib = int(result.stdout.strip().splitlines()[-1]) / 1024.0  # ru_maxrss is in KiB on Linux
    return {
        "name": f"memory: physics run on lunar-6km at true scale, {samples} samples",
        "reference_s": None, "ours_s": time.perf_counter() - started, "ratio": None,
        "peak_rss_mib": peak_mib, "target_mib": 2048,
    }  # fmt: skip


def bench_dem_window(side: int) -> dict[str, Any]:
    """Peak RSS of a swath read from a ``side`` x ``side`` float32 DEM (the ``dem window`` row).

    The DEM is written block by block (so writing it does not hold it either) into a
    temporary folder, then read by a fresh process that builds the terrain of a 3 km swath
    at 250 m around a point and prints its peak RSS; the folder is removed afterwards.
    """
    import tempfile

    import rasterio
    from rasterio.transform import from_origin
    from rasterio.windows import Window

    pixel_m, block = 5.0, 512
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "large_dem.tif"
        left, top = 20_000.0, 20_000.0 + side * pixel_m
        started = time.perf_counter()
        with rasterio.open(
            path, "w", driver="GTiff", width=side, height=side, count=1, dtype="float32",
            crs="IAU_2015:30135", transform=from_origin(left, top, pixel_m, pixel_m), nodata=-9999.0,
            tiled=True, blockxsize=block, blockysize=block, compress="deflate", predictor=3, BIGTIFF="IF_SAFER",
        ) as dataset:  # fmt: skip
            columns = np.arange(side, dtype=np.float64)
            for row in range(0, side, block):
                rows = np.arange(row, min(row + block, side), dtype=np.float64)[:, None]
                heights = 300.0 * np.sin(columns / 700.0) * np.cos(rows / 900.0) + 0.01 * (rows - columns)
                dataset.write(heights.astype(np.float32), 1, window=Window(0, row, side, len(rows)))
        write_s = time.perf_counter() - started
        centre = f"{left + side * pixel_m * 0.37},{top - side * pixel_m * 0.61}"
        with_centre_s, with_centre_mib = _peak_of_terrain(path, f"dem_center_xy_m={centre!r}, ")
        without_centre_s, without_centre_mib = _peak_of_terrain(path, "")
        file_mib = path.stat().st_size / 2**20
    return {
        "name": f"dem window: 3 km swath of a {side:,} x {side:,} float32 DEM (deflate, predictor 3, tiled)",
        "reference_s": None, "ours_s": with_centre_s, "ratio": None, "peak_rss_mib": with_centre_mib,
        "no_centre_s": without_centre_s, "no_centre_peak_rss_mib": without_centre_mib, "target_mib": 1024,
        "pixels_mib": side * side * 4 / 2**20, "file_mib": file_mib, "write_s": write_s,
    }  # fmt: skip


def _peak_of_terrain(path: Path, centre: str) -> tuple[float, float]:
    """(seconds, peak RSS in MiB) of a fresh process building a 3 km swath at 250 m of the
    DEM at ``path`` with the keyword text ``centre`` ("" for the paper's centre)."""
    code = (
        "import resource; from terrains.geotiff import terrain_from_geotiff; "
        f"t = terrain_from_geotiff({str(path)!r}, {centre}swath_m=3000.0, spacing_m=250.0); "
        "assert t.grid_shape == (13, 13), t.grid_shape; "
        # VmHWM: this process image's own peak (ru_maxrss can keep the parent's across
        # the fork and exec, and the parent has just held blocks of the DEM).
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')]; "
        "print(int(hwm[0].split()[1]) if hwm else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)"
    )
    started = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=HERE.parent)
    seconds = time.perf_counter() - started
    if result.returncode != 0:
        raise RuntimeError(f"the DEM swath read failed: {result.stderr[-2000:]}")
    return seconds, int(result.stdout.strip().splitlines()[-1]) / 1024.0  # KiB


def bench_terrain_build(name: str) -> dict[str, Any]:
    """Wall time to build a generated terrain (the crater and its field), against 10 s."""
    from rover_sim.registry import make_terrain

    started = time.perf_counter()
    make_terrain(name)
    seconds = time.perf_counter() - started
    return {
        "name": f"terrain: {name} built from its generator",
        "reference_s": None, "ours_s": seconds, "ratio": None, "build_s": seconds, "target_s": 10.0,
    }  # fmt: skip


#: The GP's hyperparameter optimisation every K samples (`models.gp.GPModel.refit_every`):
#: today's fit at every sample, then the fast step's two settings.
REFIT_EVERY = (1, 5, 10)


def bench_environment(episodes: int, samples: int) -> list[dict[str, Any]]:
    """The exploration environment in grid mode on the random-field family (its fields at
    a 2 m raster, as for training): steps per second of a random masked policy over
    ``episodes`` episodes of ``samples`` samples (the resets, which draw the field and take
    the seed samples, are timed apart), and the final RMS of the paper's learner (`rover-sim
    run --strategy active`, same fields and seeds), for each `REFIT_EVERY`. The reference
    is K = 1."""
    from rover_sim.envs.gym import ExploreEnv
    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import execute

    measured: dict[int, dict[str, float]] = {}
    for every in REFIT_EVERY:
        options = {"terrain": "random-field", "terrain_options": {"resolution_m": 2.0}, "mode": "grid",
                   "samples": samples, "model_options": {"refit_every": every}}  # fmt: skip
        env = ExploreEnv(**options)
        steps, step_s, reset_s = 0, 0.0, 0.0
        for episode in range(episodes):
            started = time.perf_counter()
            _, info = env.reset(seed=episode)
            reset_s += time.perf_counter() - started
            rng = np.random.default_rng(episode)
            terminated = False
            started = time.perf_counter()
            while not terminated:
                mask = info["action_mask"]
                _, _, terminated, _, info = env.step(int(rng.choice(np.flatnonzero(mask))))
                steps += 1
            step_s += time.perf_counter() - started
        learner = []
        for episode in range(episodes):
            config = {**options, "terrain_options": {"resolution_m": 2.0, "field_seed": episode}}
            learner.append(execute(RunConfig(**config, strategy="active", seed=episode), None)["rms"][-1])
        measured[every] = {"step_s": step_s / steps, "reset_s": reset_s / episodes,
                           "final_rms": float(np.mean(learner))}  # fmt: skip
    reference = measured[1]
    return [
        {
            "name": f"environment: grid steps at {samples} samples on random-field, GP refit every {every}",
            "reference_s": reference["step_s"],
            "ours_s": row["step_s"],
            "ratio": reference["step_s"] / row["step_s"],
            "steps_per_s": 1.0 / row["step_s"],
            "reset_s": row["reset_s"],
            "learner_final_rms": row["final_rms"],
            "learner_final_rms_k1": reference["final_rms"],
            "rms_ratio_to_k1": row["final_rms"] / reference["final_rms"],
            "target_steps_per_s": 300.0,
        }  # fmt: skip
        for every, row in measured.items()
    ]


def bench_live(pairs: int, samples: int) -> dict[str, Any]:
    """A physics run on the parabola written to its folder, with ``--live`` serving it and
    no client connected, against the same run without: median wall time over ``pairs``
    runs of each, taken in turn (so drift in the machine's speed falls on both)."""
    import tempfile

    from rover_sim.runs.options import RunConfig
    from rover_sim.runs.run import execute

    times: dict[bool, list[float]] = {False: [], True: []}
    with tempfile.TemporaryDirectory() as folder:
        for pair in range(pairs):
            for live in (False, True):
                config = RunConfig(terrain="parabola", mode="physics", samples=samples, seed=pair, render=False,
                                   live="127.0.0.1:0" if live else None)  # fmt: skip
                started = time.perf_counter()
                execute(config, Path(folder) / f"{pair}-{live}")
                times[live].append(time.perf_counter() - started)
    without, with_live = float(np.median(times[False])), float(np.median(times[True]))
    # The parts, measured alone: whole runs differ by more than they cost.
    from rover_sim.records.live import LiveAddress, LiveServer

    started = time.perf_counter()
    server = LiveServer(LiveAddress.parse("127.0.0.1:0"))
    start_s = time.perf_counter() - started
    server.channel("/bench", "bench", "jsonschema", b'{"type":"object"}')
    message = b'{"value":0.5}' * 40
    started = time.perf_counter()
    for time_ns in range(20_000):
        server.publish("/bench", time_ns, message)
    publish_s = (time.perf_counter() - started) / 20_000
    server.close()
    return {
        "name": f"live stream: a {samples}-sample physics run served with --live, no client, against none",
        "reference_s": without, "ours_s": with_live, "ratio": without / with_live,
        "slowdown": with_live / without - 1.0, "target_slowdown": 0.03, "pairs": pairs,
        "server_start_ms": start_s * 1e3, "publish_us_per_message": publish_s * 1e6,
    }  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--smoke", action="store_true", help="tiny versions of every row (CI)")
    parser.add_argument("--json", metavar="FILE", help="also write the table as a JSON list of objects")
    args = parser.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    smoke = args.smoke
    iterations, passes = (200, 50) if smoke else (10_000, 1000)
    rows: list[dict[str, Any]] = []

    def show(row: dict[str, Any]) -> None:
        rows.append(row)
        extra = ", ".join(
            f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}"
            for k, v in row.items()
            if k not in ("name", "reference_s", "ours_s", "ratio")
        )
        if row["ratio"] is None:
            print(f"{row['name']}: {extra}", flush=True)
        else:
            print(f"{row['name']}: reference {row['reference_s']:.4g} s, ours {row['ours_s']:.4g} s, "
                  f"ratio {row['ratio']:.1f}x" + (f" ({extra})" if extra else ""), flush=True)  # fmt: skip

    for surface in ("parabola", "townsend"):
        show(bench_gp(surface, seeds=1 if smoke else 3, steps=2 if smoke else 10))
    # Ten seeds: the RMS of one step varies by about 12 % from seed to seed, and a step can
    # sit on the sigmoid's early plateau for some initial weights and dropout draws with
    # either loop, so three seeds tell little apart.
    lone, lone_means = bench_bnn(seeds=2 if smoke else 10, iterations=iterations, passes=passes)
    show(lone)
    # As campaigns run BNN trials: a group in lockstep, each network exactly as alone.
    from rover_sim.runs.campaign import DEFAULT_LOCKSTEP

    show(bench_bnn_lockstep(lone, lone_means, DEFAULT_LOCKSTEP, iterations, passes))
    # The cost of the exact numerical mode, against the CPU's own kernels.
    modes = bench_numerical_modes(
        seeds=1 if smoke else 3, iterations=iterations, passes=passes, group=DEFAULT_LOCKSTEP
    )
    for row in modes:
        show(row)
    for row in bench_physics(legs=3 if smoke else 40):
        show(row)
    overhead = step_overhead()
    show(campaign_estimate(iterations, passes, scale=10_000 / iterations, overhead_s=overhead))
    show(bench_memory(samples=3, seed_samples=2) if smoke else bench_memory(samples=14, seed_samples=10))
    show(bench_terrain_build("lunar-3km" if smoke else "lunar-6km"))
    # The smoke size is the smallest past WHOLE_READ_MAX_BYTES, so that the centre's block
    # pass runs too.
    show(bench_dem_window(9000 if smoke else 20_000))
    for row in bench_environment(episodes=1 if smoke else 10, samples=15 if smoke else 60):
        show(row)
    show(bench_live(pairs=1 if smoke else 5, samples=12 if smoke else 20))
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
