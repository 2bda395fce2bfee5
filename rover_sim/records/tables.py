"""Summaries of many runs: the paper's metrics as mean ± sd per terrain × model × strategy."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from rover_sim.episode.metrics import BUDGET_FRACTIONS_PERCENT, ROUGH_SLOPE_DEG
from rover_sim.records.metrics_file import MetricsDocument
from rover_sim.registry import plugin_label, plugin_order

__all__ = ["strategy_label", "environment_label", "summarise", "markdown_table", "mean_sd", "finite_values"]


def strategy_label(document: dict[str, Any]) -> str:
    """A short name for a run's strategy, as its plugin asks (`rover_sim.registry.plugin_label`)."""
    return plugin_label("strategy", document["strategy"], document.get("strategy_options"))


def environment_label(document: dict[str, Any]) -> str:
    """A run's environment as the paper names them: the terrain, "noisy" when it had noise."""
    return document["terrain"] + (" noisy" if document.get("noise_variance") else "")


def finite_values(values: Sequence[float | None]) -> list[float]:
    """The values that are numbers and finite (None, NaN and inf dropped)."""
    return [float(v) for v in values if v is not None and math.isfinite(v)]


def mean_sd(values: Sequence[float | None], digits: int = 3) -> str:
    """``mean ± sd`` of the finite values, or a dash when there are none."""
    finite = finite_values(values)
    if not finite:
        return "—"
    return f"{np.mean(finite):.{digits}g} ± {np.std(finite):.{max(digits - 1, 1)}g}"


def _mean(values: Sequence[float | None], digits: int = 3) -> str:
    """The mean of the finite values, or a dash when there are none."""
    finite = finite_values(values)
    return f"{np.mean(finite):.{digits}g}" if finite else "—"


def _mean_or_none(values: Sequence[float]) -> float | None:
    """The mean of ``values``, or None when there are none (never NaN)."""
    return float(np.mean(values)) if values else None


def summarise(
    documents: Sequence[dict[str, Any]],
    *,
    label: Callable[[dict[str, Any]], str] = strategy_label,
    environment: Callable[[dict[str, Any]], str] = environment_label,
    order: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """One row per environment × model × strategy label, holding every trial's value per metric.

    Distances and the minimum-location error are in the paper's units (metres divided by
    the terrain's metres per unit). Convergence metrics cover converged trials only.
    Rows are sorted by terrain, then by ``order`` of labels (others after, by name), GP first.
    """
    groups: dict[tuple[str, str, str], list[MetricsDocument]] = {}
    for document in documents:
        key = (environment(document), document["model"], label(document))
        groups.setdefault(key, []).append(MetricsDocument.from_json(document))

    def sort_key(key: tuple[str, str, str]) -> tuple[Any, ...]:
        terrain, model, name = key
        position = list(order).index(name) if name in order else len(order)
        models = plugin_order("model")
        return (terrain, position, name, models.index(model) if model in models else len(models), model)

    rows = []
    for key in sorted(groups, key=sort_key):
        group = groups[key]
        unit = group[0].metres_per_unit
        converged = [d for d in group if d.convergence.converged]
        row: dict[str, Any] = {
            "terrain": key[0],
            "model": key[1],
            "strategy": key[2],
            "trials": len(group),
            "converged": len(converged),
            # None where the run ended before its first fit (a budget spent on the seed samples).
            "fit_s": [_mean_or_none([s for s in d.fit_seconds if s is not None]) for d in group],
            "final_rms": [([e for e in d.rms if e is not None] or [None])[-1] for d in group],
            "rms_c": [d.convergence.rms for d in converged],
            "i_c": [d.convergence.index + 1 for d in converged if d.convergence.index is not None],
            "d_c_units": [_divided(d.convergence.grid_distance_m, unit) for d in converged],
            "e_min_units": [_divided(d.min_location_error_m, unit) for d in group],
            "distance_units": [d.grid_distance_m[-1] / unit for d in group],
        }
        physical = [d.physics for d in group]
        if all(p is not None for p in physical):
            row["physical_units"] = [p.physical_distance_m[-1] / unit for p in physical]
            row["physical_d_c_units"] = [
                _divided(d.convergence.physics and d.convergence.physics.physical_distance_m, unit)
                for d in converged
            ]
            row["reached"] = [p.waypoints_reached for p in physical]
            row["energy_j"] = [p.energy_j[-1] for p in physical]
            # Logs from before soils lack the lab's slip and the sinkage, and those from
            # before driving slip and skid were apart lack those: None, shown as a dash.
            # Driving slip and skid are their own columns, never averaged with each other.
            row["driving_slip_percent"] = [_times(p.driving_slip, 100) for p in physical]
            row["skid_percent"] = [_times(p.skid, 100) for p in physical]
            row["sinkage_mm"] = [_times(p.sinkage_mean_m, 1000) for p in physical]
            row["failed_legs"] = [p.failed_leg_count for p in physical]
        over_budget = [d.rms_over_budget for d in group]
        if all(o is not None for o in over_budget):
            # The error on one footing: over the whole budget, the final error held to its end.
            row["rms_budget_mean"] = [o.mean_rms for o in over_budget]
            for percent in BUDGET_FRACTIONS_PERCENT:
                key = f"rms_at_{percent:g}_percent"
                row[key] = [getattr(o, key) for o in over_budget]
        by_roughness = [d.rms_by_roughness for d in group]
        if all(r is not None for r in by_roughness):
            row["rough_rms"] = [r.rough_rms for r in by_roughness]
            row["smooth_rms"] = [r.smooth_rms for r in by_roughness]
        spent = [d.spent for d in group]
        if all(s is not None for s in spent):
            # Exploring on a budget: what the battery paid, and the error against it.
            row["battery_kj"] = [s.battery_energy_j / 1000 for s in spent]
            row["mission_h"] = [s.mission_time_s / 3600 for s in spent]
            row["rms_energy_auc"] = [s.rms_energy_auc for s in spent]
            row["failed_per_km"] = [s.failed_legs_per_km for s in spent]
            row["conv_energy_kj"] = [
                _divided(d.convergence.spent and d.convergence.spent.energy_j, 1000) for d in converged
            ]
            row["ended_by_budget"] = sum(d.ended_by != "samples" for d in group)
        rows.append(row)
    return rows


def _divided(value: float | None, by: float) -> float | None:
    """``value / by``, None staying None."""
    return None if value is None else value / by


def _times(value: float | None, factor: float) -> float | None:
    """``factor * value``, None staying None."""
    return None if value is None else factor * value


def markdown_table(rows: Sequence[dict[str, Any]]) -> str:
    """The rows as a Markdown table; physical columns appear when every row has them. Every
    number's header gives its unit (paper units: the paper's distances, metres divided by
    the terrain's metres_per_unit; field units: the science field's own)."""
    physical = bool(rows) and all("physical_units" in r for r in rows)
    columns = [
        ("terrain", lambda r: r["terrain"]),
        ("model", lambda r: r["model"].upper()),
        ("strategy", lambda r: r["strategy"]),
        ("fit (s per sample)", lambda r: mean_sd(r["fit_s"])),
        ("final RMS (field units)", lambda r: mean_sd(r["final_rms"])),
        ("converged (trials)", lambda r: f"{r['converged']}/{r['trials']}"),
        ("RMS e_c (field units)", lambda r: mean_sd(r["rms_c"])),
        ("samples i_c (count)", lambda r: mean_sd(r["i_c"])),
        ("grid d_c (paper units)", lambda r: mean_sd(r["d_c_units"])),
        ("e_min (paper units)", lambda r: mean_sd(r["e_min_units"])),
        ("grid distance (paper units)", lambda r: mean_sd(r["distance_units"])),
    ]
    if physical:
        columns += [
            ("physical d_c (paper units)", lambda r: mean_sd(r["physical_d_c_units"])),
            ("physical distance (paper units)", lambda r: mean_sd(r["physical_units"])),
            ("reached (fraction)", lambda r: mean_sd(r["reached"])),
            ("motor work (J)", lambda r: mean_sd(r["energy_j"])),
            ("driving slip (%)", lambda r: mean_sd(r["driving_slip_percent"])),
            ("skid (%)", lambda r: mean_sd(r["skid_percent"])),
            ("sinkage (mm)", lambda r: mean_sd(r["sinkage_mm"])),
            ("failed legs (count)", lambda r: mean_sd(r["failed_legs"])),
        ]
    over_budget = bool(rows) and all("rms_budget_mean" in r for r in rows)
    if over_budget:
        fractions = "/".join(f"{p:g}" for p in BUDGET_FRACTIONS_PERCENT)
        columns += [
            ("mean RMS over the budget (field units)", lambda r: mean_sd(r["rms_budget_mean"])),
            (f"RMS at {fractions} % of the budget (field units)",
             lambda r: " / ".join(_mean(r[f"rms_at_{p:g}_percent"]) for p in BUDGET_FRACTIONS_PERCENT)),
        ]  # fmt: skip
    if bool(rows) and all("rough_rms" in r for r in rows):
        columns += [
            (f"RMS rough > {ROUGH_SLOPE_DEG:g}° (field units)", lambda r: mean_sd(r["rough_rms"])),
            (f"RMS smooth ≤ {ROUGH_SLOPE_DEG:g}° (field units)", lambda r: mean_sd(r["smooth_rms"])),
        ]
    if bool(rows) and all("battery_kj" in r for r in rows):
        columns += [
            ("battery (kJ)", lambda r: mean_sd(r["battery_kj"])),
            ("mission (h)", lambda r: mean_sd(r["mission_h"])),
            ("to converge (kJ)", lambda r: mean_sd(r["conv_energy_kj"])),
        ]
        if not over_budget:  # runs from before the error over the budget: the older area
            columns.append(("RMS·J area (field units × J)", lambda r: mean_sd(r["rms_energy_auc"])))
        columns += [
            ("failed legs (per km)", lambda r: mean_sd(r["failed_per_km"])),
            ("ended by budget (trials)", lambda r: f"{r['ended_by_budget']}/{r['trials']}"),
        ]
    lines = ["| " + " | ".join(name for name, _ in columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(cell(r) for _, cell in columns) + " |" for r in rows]
    return "\n".join(lines)
