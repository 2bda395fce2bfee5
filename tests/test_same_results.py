"""The same command with the same seed gives the same ``metrics.json``, timings aside.

The records in ``tests/data/same_results/`` were made by the code before ``rover_sim`` was
split into layers (commit abc1992), with the commands below; the two BNN records were made
again in the exact numerical mode (`models.numerics`), each saying where in ``recorded_on``.
A change that means to alter results rerecords them on purpose and says so in its commit::

    python tests/test_same_results.py --record [CASE ...]

Discrete results (cells, reached flags, faults, counts) must match exactly; floats within
a relative 1e-9 on x86-64. In the exact mode the BNN's numbers are the same bits on every
x86-64 machine; the GP's float64 fits may differ in their last bits between BLAS builds and
CPUs, which 1e-9 absorbs while any change of behaviour fails. On other architectures
(aarch64) the BNN's float32 training differs in about the seventh digit: there the
records are held to `OTHER_ARCHITECTURE_TOLERANCE`.
"""

from __future__ import annotations

import json
import math
import platform
import sys
from pathlib import Path

import pytest

RECORDS = Path(__file__).resolve().parent / "data" / "same_results"
#: A strategy plugin file; its path, which differs between checkouts, is not compared.
PLUGIN = Path(__file__).resolve().parent / "data" / "plugins" / "most_uncertain.py"

#: name -> the ``rover-sim run`` arguments (besides --out); grid and physics, GP and BNN.
CASES: dict[str, list[str]] = {
    "grid-gp-active-parabola": [
        "--mode", "grid", "--terrain", "parabola", "--model", "gp", "--strategy", "active",
        "--horizon", "nn", "--samples", "20", "--seed", "1",
    ],
    "grid-bnn-snake-townsend": [
        "--mode", "grid", "--terrain", "townsend", "--model", "bnn", "--strategy", "snake",
        "--model-option", "iterations=200", "--model-option", "mc_samples=50",
        "--samples", "16", "--seed", "2", "--noise", "0.01",
    ],
    "physics-gp-active-parabola": [
        "--terrain", "parabola", "--model", "gp", "--strategy", "active", "--horizon", "local",
        "--samples", "13", "--seed", "0",
    ],
    "physics-bnn-spiral-townsend": [
        "--terrain", "townsend", "--model", "bnn", "--strategy", "spiral",
        "--model-option", "iterations=150", "--model-option", "mc_samples=50",
        "--samples", "12", "--seed", "3",
    ],
    "physics-gp-active-lunar": [
        "--terrain", "lunar-3km", "--world-scale", "0.01", "--model", "gp", "--strategy", "active",
        "--horizon", "global", "--samples", "14", "--seed", "4",
    ],
    # A user's strategy file that knows only the observation from before the budget issue,
    # on soil: recorded by the code before that issue (commit b4ac56a), and again on purpose
    # when lunar-regolith moved to the Wong-Reece wheel with its published properties.
    "physics-plugin-strategy-regolith": [
        "--terrain", "parabola", "--model", "gp", "--strategy", f"{PLUGIN}:MostUncertainNeighbour",
        "--samples", "13", "--seed", "5", "--soil", "lunar-regolith",
    ],
    # Budget runs (issue 26), energy and budget keys included: the README's cost-aware run on
    # a 12 kJ battery, and the paper's learner on a soil drawn from regolith's published
    # ranges, paying two minutes for each stuck leg, until its battery is spent. Recorded
    # when the fair budget stage was built (MuJoCo 4.2.0).
    "physics-gp-cost-aware-budget": [
        "--terrain", "parabola", "--model", "gp", "--strategy", "cost_aware", "--soil", "lunar-regolith",
        "--budget-energy", "12000", "--samples", "60", "--seed", "2",
    ],
    "physics-gp-active-budget-drawn-soil": [
        "--terrain", "parabola", "--model", "gp", "--strategy", "active", "--horizon", "local",
        "--soil", "lunar-regolith", "--soil-variation", "--budget-energy", "12000", "--stuck-cost-s", "120",
        "--samples", "60", "--seed", "1",
    ],
}  # fmt: skip

#: Keys that measure the machine, not the run (the numerical mode is held to its promise by
#: tests/test_numerics.py).
TIMING_KEYS = {
    "wall_seconds", "fit_seconds", "predict_seconds", "wall_s", "rover_sim_version", "numerics", "recorded_on",
    # The file's format version (2 since metrics.json has a schema); the run's results are the rest.
    "schema_version",
}  # fmt: skip


def _run(name: str, out: Path) -> dict:
    from rover_sim.cli import main

    status = main(["run", *CASES[name], "--no-render", "--quiet", "--out", str(out)])
    assert status == 0, f"{name}: exit status {status}"
    document = _without_timings(json.loads((out / "metrics.json").read_text()))
    if document["strategy"].startswith(str(PLUGIN)):
        document["strategy"] = "most_uncertain.py:MostUncertainNeighbour"
    return document


def _without_timings(value):  # type: ignore[no-untyped-def]
    if isinstance(value, dict):
        return {k: _without_timings(v) for k, v in value.items() if k not in TIMING_KEYS}
    if isinstance(value, list):
        return [_without_timings(v) for v in value]
    return value


#: Keys that metrics.json gained after the records were made (the soil issue: the rover
#: and soil names, the lab's slip and the sinkage, per run and per leg). A run may carry
#: them beyond its record; every recorded key must still be there with its value.
ADDED_SINCE_RECORD = {
    "rover",
    "soil",
    "steady_slip",
    "sinkage_mean_m",
    "sinkage_max_m",
    "steady_advance_m",
    "steady_distance_m",
    # exploring on a budget
    "budget",
    "ended_by",
    "compute_flop",
    "driven_distance_m",
    # interfaces (issue 17): the terrain's map projection
    "projection",
    "energy_terms_j",
    "time_terms_s",
    "battery_energy_j",
    "mission_time_s",
    "rms_energy_auc",
    "failed_legs_per_km",
    "power_model",
    "drive_energy_j",
    "stopped_by",
    "cost",
    "energy_j",  # convergence.energy_j (the top-level energy_j is compared)
    "time_s",
    # driving slip and skid apart (issue 25), per run and per leg
    "driving_slip",
    "skid",
    "driving_distance_m",
    "driving_advance_m",
    "braking_distance_m",
    "braking_advance_m",
    # the error on a common footing (issue 26): over the whole budget, on rough and smooth
    # ground apart, and the names of their null reasons
    "rms_over_budget",
    "rms_by_roughness",
    "prior_rms",
    "mean_rms",
    "rms_at_25_percent",
    "rms_at_50_percent",
    "rms_at_75_percent",
    "rms_at_100_percent",
    "rough_rms",
    "smooth_rms",
    # the orbital map the strategy planned on, and a failed leg's recovery (issue 26)
    "recovery_j",
    "recovery_s",
    "stuck_cost_s",
    "tip_over_ends_run",
    "orbital_map",
}


def _differences(expected, actual, where: str = "", rel_tol: float = 1e-9) -> list[str]:  # type: ignore[no-untyped-def]
    if isinstance(expected, dict) and isinstance(actual, dict):
        extra = set(actual) - set(expected) - ADDED_SINCE_RECORD

        def added(reason_key: str) -> bool:
            return reason_key.split(".")[-1] in ADDED_SINCE_RECORD

        if where.endswith("null_reasons"):  # the reasons of the added keys' nulls may be new
            extra = {k for k in extra if not added(k)}
        if "null_reasons" in extra and all(added(k) for k in actual["null_reasons"]):
            extra.discard("null_reasons")
        missing = set(expected) - set(actual)
        found = [f"{where}: keys {sorted(missing | extra)} differ"] if missing or extra else []
        for key in sorted(set(expected) & set(actual)):
            found += _differences(expected[key], actual[key], f"{where}.{key}", rel_tol)
        return found
    if isinstance(expected, list) and isinstance(actual, list):
        if len(expected) != len(actual):
            return [f"{where}: length {len(expected)} -> {len(actual)}"]
        return [
            d
            for i, (e, a) in enumerate(zip(expected, actual, strict=True))
            for d in _differences(e, a, f"{where}[{i}]", rel_tol)
        ]
    floats = isinstance(expected, float) and isinstance(actual, (int, float)) and not isinstance(actual, bool)
    if floats and math.isclose(expected, actual, rel_tol=rel_tol, abs_tol=rel_tol * 1e-3):
        return []
    return (
        []
        if expected == actual and type(expected) is type(actual)
        else [f"{where}: {expected!r} -> {actual!r}"]
    )


#: The relative tolerance of the floats on an architecture other than x86-64's, where no MKL
#: runs and the BNN's float32 training rounds differently. Under emulation of an aarch64
#: Neoverse-N1 (see docs/determinism.md) the largest differences were 1.1e-6 (grid BNN),
#: 8.5e-8 (physics BNN) and 7.4e-10 (grid GP, too close to 1e-9 to keep that there).
OTHER_ARCHITECTURE_TOLERANCE = 1e-5
X86_64 = platform.machine().lower() in {"x86_64", "amd64"}


def tolerance(name: str) -> float:
    """Relative tolerance of a case's floats on this machine's architecture."""
    return 1e-9 if X86_64 else OTHER_ARCHITECTURE_TOLERANCE


@pytest.mark.parametrize("name", sorted(CASES))
def test_a_run_gives_the_recorded_metrics(name, tmp_path):
    expected = _without_timings(json.loads((RECORDS / f"{name}.json").read_text()))
    differences = _differences(expected, _run(name, tmp_path / name), rel_tol=tolerance(name))
    assert not differences, f"{name}: {len(differences)} differences, first: {differences[:5]}"


def test_the_comparison_sees_a_change():
    record = {"samples": [{"cell": 3, "xy": [1.0, 2.0]}], "rms": [None, 0.5]}
    assert not _differences(record, json.loads(json.dumps(record)))
    assert _differences(record, {"samples": [{"cell": 4, "xy": [1.0, 2.0]}], "rms": [None, 0.5]})
    assert _differences(record, {"samples": [{"cell": 3, "xy": [1.0, 2.0 + 1e-6]}], "rms": [None, 0.5]})
    assert _differences(record, {"samples": [{"cell": 3, "xy": [1.0, 2.0]}], "rms": [0.5, 0.5]})


if __name__ == "__main__" and sys.argv[1:2] == ["--record"]:
    import tempfile

    from models.numerics import describe_machine

    chosen = sys.argv[2:] or list(CASES)
    unknown = sorted(set(chosen) - set(CASES))
    if unknown:
        sys.exit(f"unknown cases {unknown}; the cases are: {', '.join(CASES)}")
    RECORDS.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as folder:
        for case in chosen:
            document = _run(case, Path(folder) / case)
            # Where it was recorded, for the reader (not compared: it describes the machine).
            import mujoco

            document["recorded_on"] = {**describe_machine(), "mujoco": mujoco.__version__}
            (RECORDS / f"{case}.json").write_text(json.dumps(document, indent=1) + "\n")
            print(f"recorded {case}")
