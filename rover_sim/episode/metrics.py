"""The paper's grid-abstract metrics (Eqs. 1, 10-14), and the physical ones summed over legs."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from rover_sim.episode.leg import FAULTS, LegReport

__all__ = [
    "Convergence",
    "rms_error",
    "settling_convergence",
    "cumulative_path_length",
    "min_location_error",
    "physical_metrics",
    "distance_3d",
    "null_non_finite",
    "NULL_REASONS_KEY",
    "area_under",
    "budget_metrics",
]

#: The metrics.json key that says why each null metric could not be computed (present only
#: when one could not): {dotted path: reason}.
NULL_REASONS_KEY = "null_reasons"


def rms_error(prediction: np.ndarray, truth: np.ndarray) -> float:
    """Root-mean-square error over the grid (Eq. 1), both (m,)."""
    return float(np.sqrt(np.mean((np.asarray(prediction) - np.asarray(truth)) ** 2)))


@dataclass(frozen=True)
class Convergence:
    """Where an error curve settled, if it did.

    Attributes:
        converged: whether the curve settled.
        index: position in the error curve where it settled (None if not converged).
        rms: the error there (None if not converged).
    """

    converged: bool
    index: int | None
    rms: float | None


def settling_convergence(
    errors: Sequence[float],
    *,
    band_fraction: float = 0.02,
    drop_fraction: float = 0.95,
    min_settled: int = 10,
) -> Convergence:
    """2 % settling of an error curve (Eqs. 10-12, as the paper's code computes it).

    With e0 = max(e), ef = e[-1] and band = band_fraction * (e0 - ef): the curve must
    have at least ``min_settled`` points below e0 - drop_fraction * (e0 - ef). The
    settling index is the first of those points from which every later error lies within
    +/- band of the mean of those later errors, and at least ``min_settled`` errors remain
    from there on. (The paper's code let a tail of a single point qualify, so any curve
    with ten low points "converged" at its very end, still oscillating; we ask the settled
    tail itself to be ``min_settled`` long.) A curve that never qualifies has not
    converged, which is a valid outcome.
    """
    e = np.asarray(errors, dtype=np.float64)
    if e.size == 0 or not np.all(np.isfinite(e)):
        return Convergence(False, None, None)
    e0, ef = float(e.max()), float(e[-1])
    band = band_fraction * (e0 - ef)
    below = np.flatnonzero(e < e0 - drop_fraction * (e0 - ef))
    if below.size < min_settled:
        return Convergence(False, None, None)
    # Mean and spread of every suffix e[i:], computed once from the right.
    suffix_mean = np.cumsum(e[::-1])[::-1] / np.arange(e.size, 0, -1)
    for i in below[below <= e.size - min_settled]:
        if np.all(np.abs(e[i:] - suffix_mean[i]) <= band + 1e-12):
            return Convergence(True, int(i), float(e[i]))
    return Convergence(False, None, None)


def cumulative_path_length(points: np.ndarray) -> np.ndarray:
    """(n,) distance travelled up to each of (n, d) points; 0 at the first (Eq. 13)."""
    points = np.asarray(points, dtype=np.float64)
    if len(points) == 0:
        return np.zeros(0)
    steps = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def min_location_error(grid_xy: np.ndarray, mean: np.ndarray, true_min_xy: np.ndarray) -> float:
    """Distance from the true minimum to the predicted mean's argmin over the grid (Eq. 14)."""
    predicted = np.asarray(grid_xy)[int(np.argmin(mean))]
    return float(np.linalg.norm(predicted - np.asarray(true_min_xy)))


def physical_metrics(legs: Sequence[LegReport], convergence_index: int | None) -> dict[str, Any]:
    """The physical metrics of a run from its legs (one per sample, in order)."""
    cumulative = {
        key: np.cumsum([getattr(leg, source) for leg in legs]).tolist()
        for key, source in (
            ("physical_distance_m", "distance_m"),
            ("wheel_distance_m", "wheel_distance_m"),
            ("drive_time_s", "drive_time_s"),
            ("energy_j", "energy_j"),
        )
    }
    total_path = cumulative["physical_distance_m"][-1] if legs else 0.0
    total_wheel = cumulative["wheel_distance_m"][-1] if legs else 0.0
    # The built-in faults always, and any other a user's monitor named (in order of first failure).
    reasons = list(FAULTS) + [
        f for f in dict.fromkeys(leg.fault for leg in legs) if f is not None and f not in FAULTS
    ]
    failed = {reason: sum(leg.fault == reason for leg in legs) for reason in reasons}
    steady_rolled = sum(leg.steady_distance_m for leg in legs)
    steady_advance = sum(leg.steady_advance_m for leg in legs)
    drive_time = sum(leg.drive_time_s for leg in legs)
    # Driving slip and skid from their own sums over legs: never averaged with each other.
    driving_rolled = sum(leg.driving_distance_m for leg in legs)
    driving_advance = sum(leg.driving_advance_m for leg in legs)
    braking_rolled = sum(leg.braking_distance_m for leg in legs)
    braking_advance = sum(leg.braking_advance_m for leg in legs)
    return {
        **cumulative,
        "slip": None if total_wheel <= 0 else 1.0 - total_path / total_wheel,
        "steady_slip": None if steady_rolled <= 0 else 1.0 - steady_advance / steady_rolled,
        "driving_slip": None if driving_rolled <= 0 else 1.0 - driving_advance / driving_rolled,
        "skid": None if braking_rolled <= 0 else 1.0 - braking_advance / braking_rolled,
        "sinkage_mean_m": sum(leg.sinkage_mean_m * leg.drive_time_s for leg in legs) / drive_time
        if drive_time > 0
        else 0.0,
        "sinkage_max_m": max((leg.sinkage_max_m for leg in legs), default=0.0),
        "failed_legs": failed,
        "waypoints_reached": sum(leg.fault is None and leg.reached for leg in legs) / max(len(legs), 1),
        "max_tilt_deg": max((leg.max_tilt_deg for leg in legs), default=0.0),
        "physical_distance_m_at_convergence": None
        if convergence_index is None
        else cumulative["physical_distance_m"][convergence_index],
    }


def distance_3d(xy: np.ndarray, heights: np.ndarray) -> tuple[list[float | None], str | None]:
    """Cumulative 3D path length through (n, 2) stops at (n,) heights, metres.

    Returns:
        (lengths, reason): from the first stop whose height is unknown (NaN: a data hole
        or off the map) on, the lengths are None and ``reason`` says where; else None.
    """
    xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
    heights = np.asarray(heights, dtype=np.float64)
    lengths = cumulative_path_length(np.column_stack([xy, heights])).tolist()
    unknown = np.flatnonzero(~np.isfinite(heights))
    if not len(unknown):
        return lengths, None
    first = int(unknown[0])
    x, y = (float(v) for v in xy[first])
    reason = (
        f"sample {first} stopped at ({x:.1f}, {y:.1f}) m, where the elevation has no data "
        "(a hole in the DEM or off its edge), so the 3D distance from there on is unknown"
    )
    return [*lengths[:first], *([None] * (len(lengths) - first))], reason


def null_non_finite(document: dict[str, Any], reasons: dict[str, str] | None = None) -> dict[str, Any]:
    """``document`` with every NaN or infinite number replaced by None, and the reasons in
    `NULL_REASONS_KEY`: those given (dotted key paths) and, for any other non-finite value
    found, that it came out non-finite. So one bad number never costs a run its metrics.
    """
    found = dict(reasons or {})

    def clean(value: Any, path: str) -> Any:
        if isinstance(value, dict):
            return {k: clean(v, f"{path}.{k}" if path else str(k)) for k, v in value.items()}
        if isinstance(value, (list, tuple)):
            return [clean(v, f"{path}[{i}]") for i, v in enumerate(value)]
        if isinstance(value, float) and not math.isfinite(value):
            key = path.split("[")[0]
            found.setdefault(key, f"computed as {value!r} (not a finite number)")
            return None
        return value

    cleaned = clean(document, "")
    if found:
        cleaned[NULL_REASONS_KEY] = {**cleaned.get(NULL_REASONS_KEY, {}), **found}
    return cleaned


def area_under(x: Sequence[float], y: Sequence[float | None]) -> float | None:
    """Trapezoidal area under y(x) over the points where y is known (x increasing); None
    with fewer than two such points."""
    pairs = [(float(a), float(b)) for a, b in zip(x, y, strict=True) if b is not None]
    if len(pairs) < 2:
        return None
    xs, ys = np.array(pairs).T
    return float(np.sum(0.5 * (ys[1:] + ys[:-1]) * np.diff(xs)))


def budget_metrics(
    *,
    rms: Sequence[float | None],
    costs: Sequence[dict[str, float]] | None,
    driven_m: Sequence[float],
    failed_legs: int | None,
    convergence_index: int | None,
) -> tuple[dict[str, Any], dict[str, str]]:
    """What a run spent, and its error against it: the metrics.json keys of budgets and
    battery energy (``convergence`` holds the keys to add to the run's own), and the
    reasons of those that are null.

    Args:
        rms: (n,) error after each sample (None before the first fit).
        costs: (n,) each sample's own energy terms (J) and time terms (s), as
            `rover_sim.episode.budget.EnergyLedger.add_sample` books them (physics mode).
        driven_m: (n,) cumulative distance driven.
        failed_legs: legs that ended in a fault (physics mode).
        convergence_index: the sample where the error settled, if it did.
    """
    from rover_sim.episode.budget import ENERGY_TERMS, TIME_TERMS

    out: dict[str, Any] = {"driven_distance_m": list(driven_m)}
    reasons: dict[str, str] = {}
    if costs is None:
        return out, reasons

    def cumulative(keys: Sequence[str]) -> dict[str, list[float]]:
        totals = {key: 0.0 for key in keys}
        series: dict[str, list[float]] = {key: [] for key in keys}
        for cost in costs:
            for key in keys:
                totals[key] += cost.get(key, 0.0)  # a log from before a term existed lacks it
                series[key].append(totals[key])
        return series

    energy, times = cumulative(ENERGY_TERMS), cumulative(TIME_TERMS)
    total_j = [sum(values) for values in zip(*energy.values(), strict=True)]
    total_s = [sum(values) for values in zip(*times.values(), strict=True)]
    out["energy_terms_j"] = {**energy, "total_j": total_j}
    out["time_terms_s"] = {**times, "total_s": total_s}
    out["battery_energy_j"] = total_j[-1] if total_j else 0.0
    out["mission_time_s"] = total_s[-1] if total_s else 0.0
    out["rms_energy_auc"] = area_under(total_j, rms)
    if out["rms_energy_auc"] is None:
        reasons["rms_energy_auc"] = "fewer than two samples with a model fit: no curve to integrate"
    driven_km = (driven_m[-1] if len(driven_m) else 0.0) / 1000.0
    if failed_legs is not None:
        out["failed_legs_per_km"] = failed_legs / driven_km if driven_km > 0 else None
        if driven_km <= 0:
            reasons["failed_legs_per_km"] = "the rover drove no distance"
    index = convergence_index
    out["convergence"] = {
        "energy_j": None if index is None else total_j[index],
        "time_s": None if index is None else total_s[index],
    }
    return out, reasons


#: The slips a run and each leg report, and why each is null when it is: each is measured
#: over steady driving only (straight, at speed, past the first second), the driving slip
#: over the part of it in which the motors pushed, the skid over the part in which they braked.
SLIP_NULL_REASONS = {
    "steady_slip": "no steady driving (straight, at speed, past the first second) to measure the lab's slip over",
    "driving_slip": (
        "no steady driving (straight, at speed, past the first second) in which the drive motors "
        "pushed the rover forward, to measure the driving slip over"
    ),
    "skid": (
        "no steady driving (straight, at speed, past the first second) in which the drive motors "
        "held the rover back (braking downhill), to measure the skid over"
    ),
}
SLIP_KEYS = tuple(SLIP_NULL_REASONS)


def slip_null_reasons(run: Mapping[str, float | None], legs: Sequence[LegReport | None]) -> dict[str, str]:
    """Null reasons (metrics.json's dotted keys) of the run's slips (``run``: `SLIP_KEYS` ->
    value) and each leg's, for the run's document and for its report rebuilt from the log alike."""
    reasons = {key: reason for key, reason in SLIP_NULL_REASONS.items() if run.get(key) is None}
    for i, leg in enumerate(legs):
        if leg is not None:
            for key, reason in SLIP_NULL_REASONS.items():
                if getattr(leg, key) is None:
                    reasons[f"samples[{i}].leg.{key}"] = reason
    return reasons
