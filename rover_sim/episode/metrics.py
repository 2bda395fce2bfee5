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
    "BUDGET_FRACTIONS_PERCENT",
    "ROUGH_SLOPE_DEG",
    "prior_errors",
    "rms_over_budget",
    "spent_against_budget",
    "rms_by_roughness",
    "common_error_metrics",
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


#: The shares of the budget at which metrics.json gives the RMS error in force, percent.
BUDGET_FRACTIONS_PERCENT = (25, 50, 75, 100)

#: A planning cell is "rough" when the steep tenth of the TRUE ground within it (the 90th
#: percentile of the elevation raster's pixel slopes in the cell's square) is steeper than
#: this, degrees. 15 degrees is the slope that VIPER's traverse planning treats as its
#: nominal limit on regolith (MGRU3 is VIPER's mobility test unit): beyond it a wheeled
#: rover's slip on loose regolith climbs steeply, legs fail and the samples there are
#: costly, which is where a learner that avoids risk may leave its error. One fixed
#: threshold, for every strategy and every run, so that the split is a measure of the ground.
ROUGH_SLOPE_DEG = 15.0


def prior_errors(values: Sequence[float | None], truth: np.ndarray) -> tuple[float, list[float]] | str:
    """The prior error: what a learner's error is while it has no fitted model, field units.

    With no model, the best prediction a learner can make of the field is one constant, and
    the one it can know is the mean of the values it has measured so far; before its first
    measurement, the first sample's value (the first thing it will know). Its error is the
    RMS error of that constant against the truth over the planning cells. The rule is the
    same for every strategy; the values are each run's own, so a run is charged for what it
    actually knew. (The field's own spread, the error of the best constant of all, would
    need the true mean, which no learner has before its fit: with it, a run that never
    fitted would score better than one whose first fits were still rough.)

    Args:
        values: (n,) the value measured at each sample (None: none measured there).
        truth: (m,) the true field at the planning cells (NaN: unknown, left out).

    Returns:
        (before, after): the error before the first sample, and (n,) the error after each
        sample; or, when it cannot be computed (no value measured, no finite truth), why.
    """
    field = np.asarray(truth, dtype=np.float64)
    field = field[np.isfinite(field)]
    measured = [float(v) for v in values if v is not None and math.isfinite(v)]
    if not field.size:
        return "the field has no known value on the planning grid"
    if not measured:
        return "the run measured no value: no constant to predict with"

    def error(constant: float) -> float:
        return float(np.sqrt(np.mean((field - constant) ** 2)))

    after, total, count = [], 0.0, 0
    for value in values:
        if value is not None and math.isfinite(value):
            total, count = total + float(value), count + 1
        after.append(error(total / count) if count else error(measured[0]))
    return error(measured[0]), after


def _rms_step(
    spent: np.ndarray, rms: Sequence[float | None], before: float, prior: Sequence[float]
) -> tuple[np.ndarray, np.ndarray]:
    """The RMS error as a step function of what was spent: (k,) breakpoints and (k,) errors,
    the error ``errors[j]`` in force from ``breakpoints[j]`` until the next breakpoint:
    ``before`` from 0 to the first sample, the prior error ``prior[i]`` after each sample
    until the first fit, each fit's error after it. A None after a fit (no new fit) keeps
    the error in force."""
    points, errors = [0.0], [before]
    fitted = False
    for x, error, unfitted in zip(spent, rms, prior, strict=True):
        if error is not None and math.isfinite(error):
            fitted = True
            points.append(float(x))
            errors.append(float(error))
        elif not fitted:
            points.append(float(x))
            errors.append(float(unfitted))
    return np.asarray(points), np.asarray(errors)


def rms_over_budget(
    spent: Sequence[float],
    rms: Sequence[float | None],
    *,
    budget: float,
    prior: float | Sequence[float],
    prior_before: float | None = None,
    fractions_percent: Sequence[float] = BUDGET_FRACTIONS_PERCENT,
) -> dict[str, Any]:
    """The RMS error over the whole budget, on one footing for every run.

    The error is a step function of what the run had spent (battery energy, time, distance
    or samples): the prior error until the first fit (`prior_errors`), then each sample's
    error from the moment that sample (and its fit) was paid for until the next one, and
    the final error held from the run's end to the budget's, so a run that stops early is
    charged its final error for what it left unspent. Spending past the budget is not counted.

    Args:
        spent: (n,) cumulative spend after each sample, increasing, in the budget's unit.
        rms: (n,) RMS error after each sample (None before the first fit), field units.
        budget: the budget, > 0, in the unit of ``spent``.
        prior: (n,) the prior error after each sample, field units (one number: the same
            after every sample).
        prior_before: the prior error before the first sample (default: ``prior``'s first).
        fractions_percent: shares of the budget at which to read the error in force.

    Returns:
        ``mean_rms``: the area under the step function over [0, budget], divided by the
        budget (a mean RMS over the budget, field units); ``rms_at_P_percent`` for each P of
        ``fractions_percent``: the error in force when P % of the budget had been spent
        (field units).
    """
    if not (math.isfinite(budget) and budget > 0):
        raise ValueError(f"the budget must be a finite number > 0, got {budget!r}")
    after = [float(prior)] * len(rms) if isinstance(prior, (int, float)) else [float(p) for p in prior]
    if prior_before is None:
        prior_before = float(prior) if isinstance(prior, (int, float)) else after[0]
    points, errors = _rms_step(np.asarray(spent, dtype=np.float64), rms, prior_before, after)
    ends = np.append(points[1:], budget)
    widths = np.clip(np.minimum(ends, budget) - np.minimum(points, budget), 0.0, None)
    out: dict[str, Any] = {"mean_rms": float(np.sum(widths * errors) / budget)}
    for percent in fractions_percent:
        at = budget * percent / 100.0
        # The last step that had begun by then (the final error once the run has ended).
        index = int(np.searchsorted(points, at * (1 + 1e-12), side="right")) - 1
        out[f"rms_at_{percent:g}_percent"] = float(errors[max(index, 0)])
    return out


#: What a run's RMS error is integrated over, in order of precedence: (budget key, spend
#: key). Runs with no budget at all are measured over their sample count.
SPENT_AXES = (("energy_j", "energy_j"), ("time_s", "time_s"), ("distance_m", "distance_m"))


def spent_against_budget(
    *,
    budget: Mapping[str, float | None],
    sample_budget: int,
    total_j: Sequence[float] | None,
    total_s: Sequence[float] | None,
    driven_m: Sequence[float],
    samples: int,
) -> tuple[str, float, list[float]] | str:
    """The axis a run's error is measured against, the budget on it and what it spent.

    The first budget the run had of energy (J), time (s) and distance (m), in that order;
    without any, the sample count. Energy and time need the battery's books (physics mode
    with a power model): without them the axis cannot be built.

    Args:
        budget: the run's budgets (`rover_sim.episode.budget.Budget.as_dict`'s keys).
        sample_budget: the samples the run was allowed.
        total_j, total_s: (n,) cumulative battery energy and mission time, or None.
        driven_m: (n,) cumulative distance driven.
        samples: n, the samples the run took.

    Returns:
        (axis, budget, (n,) spend) with axis one of "energy_j", "time_s", "distance_m",
        "samples"; or, when the axis cannot be built, the reason.
    """
    series = {"energy_j": total_j, "time_s": total_s, "distance_m": driven_m}
    for key, _ in SPENT_AXES:
        limit = budget.get(key)
        if limit is None:
            continue
        spent = series[key]
        if spent is None:
            return f"the run had a {key} budget but no battery books to measure its spend against"
        if len(spent) != samples:
            return f"the run's {key} spend has {len(spent)} entries for its {samples} samples"
        return key, float(limit), [float(x) for x in spent]
    return "samples", float(sample_budget), [float(i + 1) for i in range(samples)]


def rms_by_roughness(
    prediction: np.ndarray | None,
    truth: np.ndarray,
    rough_slope_deg: np.ndarray,
    *,
    threshold_deg: float = ROUGH_SLOPE_DEG,
) -> tuple[dict[str, Any], dict[str, str]]:
    """The final RMS error on the rough cells and on the smooth cells apart.

    A cell is rough when ``rough_slope_deg`` (the steep tenth of the TRUE ground within it)
    is above ``threshold_deg``, smooth when at or below it; cells whose roughness, truth or
    prediction is unknown (NaN) are in neither.

    Args:
        prediction: (m,) the final predicted mean on the planning cells, or None (no fit).
        truth: (m,) the true field there.
        rough_slope_deg: (m,) each cell's roughness, degrees.
        threshold_deg: the roughness above which a cell is rough, degrees.

    Returns:
        (record, reasons): ``threshold_deg``, ``rough_cells``, ``smooth_cells`` (counts),
        ``rough_rms`` and ``smooth_rms`` (field units; None when the set is empty or the
        run never fitted), and the reasons of those that are None, by key.
    """
    truth = np.asarray(truth, dtype=np.float64)
    slope = np.asarray(rough_slope_deg, dtype=np.float64)
    known = np.isfinite(slope) & np.isfinite(truth)
    if prediction is not None:
        prediction = np.asarray(prediction, dtype=np.float64)
        known &= np.isfinite(prediction)
    rough, smooth = known & (slope > threshold_deg), known & (slope <= threshold_deg)
    out: dict[str, Any] = {
        "threshold_deg": float(threshold_deg),
        "rough_cells": int(rough.sum()),
        "smooth_cells": int(smooth.sum()),
    }
    reasons: dict[str, str] = {}
    for name, cells, words in (
        ("rough_rms", rough, f"steeper than {threshold_deg:g} deg"),
        ("smooth_rms", smooth, f"at most {threshold_deg:g} deg steep"),
    ):
        if prediction is None:
            out[name], reasons[name] = None, "the run never fitted its model: no prediction to score"
        elif not cells.any():
            out[name] = None
            reasons[name] = (
                f"no planning cell whose true ground (the 90th percentile of its pixel slopes) is {words}"
            )
        else:
            out[name] = rms_error(prediction[cells], truth[cells])
    return out, reasons


def common_error_metrics(
    *,
    rms: Sequence[float | None],
    values: Sequence[float | None],
    truth: np.ndarray,
    budget: Mapping[str, float | None],
    sample_budget: int,
    total_j: Sequence[float] | None,
    total_s: Sequence[float] | None,
    driven_m: Sequence[float],
) -> tuple[dict[str, Any], dict[str, str]]:
    """metrics.json's ``rms_over_budget``: the run's error over the budget it had
    (`spent_against_budget`, `rms_over_budget`, with the prior error of `prior_errors`),
    and the reasons (dotted keys) of the values that are null.

    Args:
        rms: (n,) RMS error after each sample (None before the first fit), field units.
        values: (n,) the value measured at each sample (None: none).
        truth: (m,) the true field at the planning cells.
        budget: the run's budgets (``energy_j``, ``time_s``, ``distance_m``; None: none).
        sample_budget: the samples the run was allowed.
        total_j, total_s: (n,) cumulative battery energy (J) and mission time (s), or None
            without the battery's books.
        driven_m: (n,) cumulative distance driven, m.

    ``prior_rms`` is the prior error in force when the first fit replaced it (the constant
    at the mean of the samples that fit was made from), or at the run's end when it never fitted.
    """
    keys = ["mean_rms", *(f"rms_at_{p:g}_percent" for p in BUDGET_FRACTIONS_PERCENT)]
    record: dict[str, Any] = {"spent": None, "budget": None, "prior_rms": None}
    reasons: dict[str, str] = {}
    axis = spent_against_budget(
        budget=budget, sample_budget=sample_budget, total_j=total_j, total_s=total_s,
        driven_m=driven_m, samples=len(rms),
    )  # fmt: skip
    prior = prior_errors(values, truth)
    if not isinstance(prior, str):
        fits = [i for i, e in enumerate(rms) if e is not None and math.isfinite(e)]
        # The samples a first fit is made from include its own: the prior just before it.
        at = fits[0] - 1 if fits else len(rms) - 1
        record["prior_rms"] = prior[1][at] if at >= 0 else prior[0]
    else:
        reasons["rms_over_budget.prior_rms"] = prior
    why = axis if isinstance(axis, str) else None
    if why is None:
        record["spent"], record["budget"] = axis[0], axis[1]
        if isinstance(prior, str):
            why = f"no prior error to start from: {prior}"
    if why is not None:
        record.update(dict.fromkeys(keys))
        reasons.update({f"rms_over_budget.{key}": why for key in keys})
        return record, reasons
    record.update(rms_over_budget(axis[2], rms, budget=axis[1], prior=prior[1], prior_before=prior[0]))
    return record, reasons
