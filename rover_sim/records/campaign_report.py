"""The report of a campaign (or a comparison): the paper's Figures 8-13 and tables of every metric.

`write_campaign_report` reads every finished trial's ``metrics.json`` under a campaign
folder (``DIR/trials/*``) or a comparison folder (``DIR/*``) and writes, into
``DIR/report/``:

- ``fig08_training_time.png``: model fit time per sample (log axis);
- ``fig09_training_time_per_sample.png``: fit time against sample count in one trial per
  model, in the environment and strategy with the most samples (the paper shows lunar
  3 km with AL-nn; the longest curve shows the growth best);
- ``fig10_rms_at_convergence.png``: RMS error at convergence e_c (log axis);
- ``fig11_samples_to_convergence.png``: samples until convergence i_c;
- ``fig12_distance_to_convergence.png``: distance until convergence d_c, grid and
  physical side by side when the trials drove;
- ``fig13_min_location_error.png``: distance between the true and predicted minimum;
- ``fig14_rms_vs_energy.png`` (physics): RMS error against the battery energy spent, one
  line per strategy and model in each environment, the mean over seeds with a band of one
  standard deviation (a trial's error at energy E is its error after the last sample
  paid for by E);
- ``fig15_final_rms_vs_energy.png`` (physics): each trial's final RMS error against the
  energy it spent, one point per trial;
- ``fig16_by_strategy.png``: every trial's final RMS error, and its failed legs where the
  trials drove, per strategy in each terrain group (realisations pooled, as ``paired.md``
  pairs them), with the mean and the median marked: the spread and the heavy tails that a
  mean ± sd hides;
- ``paired.md``: the campaign's primary comparisons (its ``[[primary]]`` entries), with
  raw and Holm-adjusted p-values, then every pair of strategies run with the same model in
  the same terrain group as exploratory tests, trials paired by terrain realisation and
  start seed, on final RMS error, mean RMS over the budget, battery energy and failed
  legs: the mean difference and an exact two-sided sign-flip (permutation) test of it, or
  "descriptive" where the pairs are too few for p < 0.05 (`rover_sim.records.paired`);
- ``summary.md`` and ``summary.csv``: mean, standard deviation and count of every metric
  per environment × strategy × model; ``trials.csv``: one row per trial.

Bars are means over trials with ± one standard deviation; convergence metrics cover the
converged trials only, and a group where no trial converged is marked "n.c.".
Distances and location errors are in the paper's units (metres per terrain unit).
"""

from __future__ import annotations

import csv
import json
import math
import warnings
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from rover_sim.errors import UserError
from rover_sim.files import atomic_path, write_text_atomic
from rover_sim.records import paired
from rover_sim.records.figures import new_figure, save_figure
from rover_sim.records.metrics_file import MetricsDocument
from rover_sim.records.paired import sign_flip_p
from rover_sim.records.tables import (
    environment_label,
    finite_values,
    markdown_table,
    strategy_label,
    summarise,
)
from rover_sim.registry import label_order, plugin_colour, plugin_order

__all__ = ["load_results", "sign_flip_p", "write_campaign_report"]

#: Colours of models whose plugin names none.
OTHER_COLOURS = ("#2ca02c", "#9467bd", "#8c564b", "#e377c2")


def _model_colours(models: Sequence[str]) -> dict[str, str]:
    """Each model's colour: its plugin's (`rover_sim.registry.plugin_colour`), else the next spare one."""
    spare = iter(OTHER_COLOURS * (1 + len(models) // len(OTHER_COLOURS)))
    return {model: plugin_colour("model", model) or next(spare) for model in models}


#: (file stem, row key, title, y label, log axis, physical row key)
FIGURES: tuple[tuple[str, str, str, str, bool, str | None], ...] = (
    ("fig08_training_time", "fit_s", "Training time", "fit time per sample [s]", True, None),
    ("fig10_rms_at_convergence", "rms_c", "RMS error at convergence", "RMS error e_c", True, None),
    ("fig11_samples_to_convergence", "i_c", "Samples until convergence", "samples i_c", False, None),
    ("fig12_distance_to_convergence", "d_c_units", "Distance until convergence",
     "distance d_c [paper units]", False, "physical_d_c_units"),
    ("fig13_min_location_error", "e_min_units", "Minimum-location error",
     "position error e_min [paper units]", False, None),
)  # fmt: skip

#: Columns of summary.csv: (name, row key).
SUMMARY_METRICS = (
    ("fit_s_per_sample", "fit_s"), ("final_rms", "final_rms"), ("rms_at_convergence", "rms_c"),
    ("samples_to_convergence", "i_c"), ("grid_distance_to_convergence", "d_c_units"),
    ("physical_distance_to_convergence", "physical_d_c_units"), ("min_location_error", "e_min_units"),
    ("grid_distance", "distance_units"), ("physical_distance", "physical_units"),
    ("waypoints_reached", "reached"), ("energy_j", "energy_j"), ("battery_energy_kj", "battery_kj"),
    ("mission_time_h", "mission_h"), ("energy_to_convergence_kj", "conv_energy_kj"),
    ("mean_rms_over_budget", "rms_budget_mean"), ("rms_at_25_percent", "rms_at_25_percent"),
    ("rms_at_50_percent", "rms_at_50_percent"), ("rms_at_75_percent", "rms_at_75_percent"),
    ("rms_at_100_percent", "rms_at_100_percent"), ("rough_rms", "rough_rms"), ("smooth_rms", "smooth_rms"),
    ("failed_legs_per_km", "failed_per_km"),
)  # fmt: skip


def load_results(folder: str | Path) -> tuple[list[dict[str, Any]], dict[int, str]]:
    """Every finished trial's metrics under ``folder`` and each one's environment label.

    Raises:
        UserError: the folder does not exist or holds no finished trial.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"{str(folder)!r} is not a folder")
    trials = folder / "trials"
    paths = sorted((trials if trials.is_dir() else folder).glob("*/metrics.json"))
    labels: dict[str, str] = {}
    manifest = folder / "campaign.json"
    if manifest.exists():
        try:
            labels = {e["id"]: e["environment"] for e in json.loads(manifest.read_text())["trials"]}
        except (ValueError, KeyError, TypeError):
            labels = {}
    documents, environments = [], {}
    for path in paths:
        try:
            document = json.loads(path.read_text())
            MetricsDocument.from_json(document)  # a run's metrics, of this release or an older one
        except ValueError as error:
            raise UserError(
                f"{path} is not a run's metrics.json ({error}); remove that trial's folder and re-run"
            ) from None
        document["_trial"] = path.parent.name
        documents.append(document)
        environments[id(document)] = labels.get(path.parent.name) or environment_label(document)
    if not documents:
        raise UserError(
            f"{str(folder)!r} holds no finished trial (no run.mcap and no */metrics.json); "
            "pass a run folder, a campaign's --out folder or a comparison's --out folder"
        )
    return documents, environments


def _environment_order(folder: Path, present: list[str]) -> list[str]:
    """Environments in the campaign file's order (from its manifest), else the terrain
    registry's (each terrain before its noisy variant)."""
    listed: list[str] = []
    try:
        listed = [e["environment"] for e in json.loads((folder / "campaign.json").read_text())["trials"]]
    except (OSError, ValueError, KeyError, TypeError):
        pass
    registry_order = [label for name in plugin_order("terrain") for label in (name, f"{name} noisy")]
    return _ordered(present, list(dict.fromkeys(listed)) or registry_order)


def _stats(values: Sequence[float | None]) -> tuple[float, float, int]:
    finite = finite_values(values)
    if not finite:
        return math.nan, math.nan, 0
    return float(np.mean(finite)), float(np.std(finite)), len(finite)


def _ordered(names: Sequence[str], order: Sequence[str]) -> list[str]:
    unique = list(dict.fromkeys(names))
    return [n for n in order if n in unique] + sorted(n for n in unique if n not in order)


def _bar_figure(
    rows: list[dict[str, Any]],
    key: str,
    title: str,
    ylabel: str,
    log: bool,
    physical_key: str | None,
    path: Path,
    order: Sequence[str] = (),
) -> None:
    from matplotlib.patches import Patch

    environments = _ordered([r["terrain"] for r in rows], order)
    models = _ordered([r["model"] for r in rows], plugin_order("model"))
    physical = physical_key is not None and all(physical_key in r for r in rows)
    kinds = [("grid", key)] + ([("physical", physical_key)] if physical else [])
    columns = min(3, len(environments))
    lines = math.ceil(len(environments) / columns)
    figure = new_figure(5.2 * columns, 3.6 * lines)
    axes = figure.subplots(lines, columns, squeeze=False)
    colour = _model_colours(models)
    for axis, environment in zip(axes.flat, environments, strict=False):
        group = {(r["strategy"], r["model"]): r for r in rows if r["terrain"] == environment}
        strategies = _ordered([s for s, _ in group], label_order("strategy"))
        here = [m for m in models if any(m == model for _, model in group)]  # no empty slots
        width = 0.8 / (len(here) * len(kinds))
        top = 0.0
        for position, strategy in enumerate(strategies):
            for m_index, model in enumerate(here):
                row = group.get((strategy, model))
                for k_index, (kind, row_key) in enumerate(kinds):
                    x = position - 0.4 + width * (m_index * len(kinds) + k_index + 0.5)
                    if row is None:
                        continue
                    mean, sd, count = _stats(row[row_key])
                    if count == 0:
                        axis.text(x, 0.02, "n.c.", ha="center", va="bottom", fontsize=7, color="dimgray",
                                  transform=axis.get_xaxis_transform())  # fmt: skip
                        continue
                    lower = min(sd, mean * 0.999) if log else sd  # keep log bars above zero
                    axis.bar(x, mean, width * 0.92, color=colour[model], alpha=1.0 if kind == "grid" else 0.55,
                             hatch=None if kind == "grid" else "//", edgecolor="black", linewidth=0.4,
                             yerr=[[lower], [sd]], capsize=2, error_kw={"linewidth": 0.8})  # fmt: skip
                    top = max(top, mean + sd)
        axis.set_xticks(range(len(strategies)), strategies, rotation=20, fontsize=8)
        axis.set_title(environment, fontsize=10)
        axis.set_ylabel(ylabel, fontsize=8)
        if log:
            axis.set_yscale("log")
        elif top > 0:
            axis.set_ylim(0, top * 1.12)
        axis.grid(axis="y", alpha=0.3, which="both")
        axis.set_axisbelow(True)
    for axis in list(axes.flat)[len(environments) :]:
        axis.set_visible(False)
    handles = [Patch(facecolor=colour[m], edgecolor="black", label=m.upper()) for m in models]
    if physical:
        handles += [Patch(facecolor="white", edgecolor="black", label="grid (planned)"),
                    Patch(facecolor="white", edgecolor="black", hatch="//", label="physical (driven)")]  # fmt: skip
    figure.legend(handles=handles, loc="outside upper right", fontsize=8, ncol=len(handles), frameon=False)
    figure.suptitle(f"{title} (mean ± sd over trials)", x=0.01, ha="left", fontsize=11)
    save_figure(figure, path, 110)


def _training_time_figure(documents: list[dict[str, Any]], environment: Callable[[dict[str, Any]], str],
                          path: Path) -> str:  # fmt: skip
    """Fig. 9: fit time against samples in one trial per model; returns what it shows."""

    def preference(document: dict[str, Any]) -> tuple[Any, ...]:
        # The longest curve shows best how fit time grows with the samples.
        return (
            -len(document["fit_seconds"]),
            document["seed"],
            environment(document),
            strategy_label(document),
        )

    best = min(documents, key=preference)
    chosen = [d for d in documents if environment(d) == environment(best)
              and strategy_label(d) == strategy_label(best) and d["seed"] == best["seed"]]  # fmt: skip
    figure = new_figure(6.4, 3.8)
    axis = figure.subplots()
    models = plugin_order("model")
    colours = _model_colours(sorted({d["model"] for d in chosen}))
    for document in sorted(
        chosen, key=lambda d: (models.index(d["model"]) if d["model"] in models else len(models), d["model"])
    ):
        times = np.array([np.nan if t is None else t for t in document["fit_seconds"]], dtype=float)
        samples = np.arange(1, len(times) + 1)
        model = document["model"]
        axis.plot(samples, times, label=model.upper(), color=colours[model])
    axis.set_yscale("log")
    axis.set_xlabel("samples taken")
    axis.set_ylabel("fit time [s]")
    shown = f"{environment(best)}, {strategy_label(best)}, seed {best['seed']}"
    axis.set_title(f"Training time per sample: {shown}", fontsize=10)
    axis.grid(alpha=0.3, which="both")
    axis.legend(fontsize=8)
    save_figure(figure, path, 110)
    return shown


def _energy_curve(document: dict[str, Any], energies_kj: np.ndarray) -> np.ndarray:
    """A trial's RMS error at each of ``energies_kj``: its error after the last fitted sample
    whose cumulative battery energy is within it (NaN before the first)."""
    run = MetricsDocument.from_json(document)
    if run.spent is None:
        raise ValueError("a trial without battery books has no curve against energy")
    spent = np.array(run.spent.energy_terms_j.total_j, dtype=np.float64) / 1000
    rms = np.array([np.nan if e is None else e for e in run.rms], dtype=np.float64)
    known = np.isfinite(rms)
    spent, rms = spent[known], rms[known]
    index = np.searchsorted(spent, energies_kj, side="right") - 1
    return np.where(index >= 0, rms[np.clip(index, 0, None)] if len(rms) else np.nan, np.nan)


def _groups(documents: list[dict[str, Any]], environment: Callable[[dict[str, Any]], str],
            order: Sequence[str]) -> dict[str, dict[tuple[str, str], list[dict[str, Any]]]]:  # fmt: skip
    """{environment: {(strategy label, model): trials}}, environments in ``order``."""
    found: dict[str, dict[tuple[str, str], list[dict[str, Any]]]] = {}
    for name in _ordered([environment(d) for d in documents], order):
        found[name] = {}
    for document in documents:
        found[environment(document)].setdefault((strategy_label(document), document["model"]), []).append(
            document
        )
    return found


def _energy_figures(documents: list[dict[str, Any]], environment: Callable[[dict[str, Any]], str],
                    order: Sequence[str], out: Path) -> list[Path]:  # fmt: skip
    """Figs. 14 and 15: RMS against battery energy, per environment."""
    groups = _groups(documents, environment, order)
    strategies = _ordered([strategy_label(d) for d in documents], label_order("strategy"))
    palette = {name: f"C{i % 10}" for i, name in enumerate(strategies)}
    styles = {model: style for model, style in zip(_ordered([d["model"] for d in documents],
              plugin_order("model")), ("-", "--", ":", "-."), strict=False)}  # fmt: skip
    columns = min(3, len(groups))
    lines = math.ceil(len(groups) / columns)
    written = []
    for stem, kind in (("fig14_rms_vs_energy", "curve"), ("fig15_final_rms_vs_energy", "final")):
        figure = new_figure(5.6 * columns, 4.0 * lines)
        axes = figure.subplots(lines, columns, squeeze=False)
        for axis, (name, group) in zip(axes.flat, groups.items(), strict=False):
            runs = {id(d): MetricsDocument.from_json(d) for trials in group.values() for d in trials}
            top = max(run.spent.energy_terms_j.total_j[-1] for run in runs.values() if run.spent) / 1000
            energies = np.linspace(0.0, top, 200)
            for (strategy, model), trials in sorted(
                group.items(), key=lambda item: strategies.index(item[0][0])
            ):
                label = strategy if len(styles) == 1 else f"{strategy} ({model.upper()})"
                colour, style = palette[strategy], styles.get(model, "-")
                if kind == "curve":
                    curves = np.array([_energy_curve(d, energies) for d in trials])
                    counted = np.isfinite(curves).sum(axis=0)
                    shown = counted >= max(1, len(trials) // 2)  # where most trials still run
                    with warnings.catch_warnings():  # energies no trial reached are NaN, not shown
                        warnings.simplefilter("ignore", RuntimeWarning)
                        mean, sd = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
                    axis.plot(energies[shown], mean[shown], style, color=colour, lw=1.4, label=label)
                    axis.fill_between(energies[shown], (mean - sd)[shown], (mean + sd)[shown],
                                      color=colour, alpha=0.15, lw=0)  # fmt: skip
                else:
                    spent = [runs[id(d)].spent.battery_energy_j / 1000 for d in trials]
                    final = [([e for e in runs[id(d)].rms if e is not None] or [np.nan])[-1] for d in trials]
                    axis.scatter(spent, final, s=22, color=colour, marker="o" if style == "-" else "^",
                                 edgecolors="black", linewidths=0.4, label=label)  # fmt: skip
            budgets = {run.budget.energy_j for run in runs.values()} - {None}
            for budget in budgets:
                axis.axvline(budget / 1000, color="black", ls="--", lw=0.8)
            axis.set_title(name, fontsize=10)
            axis.set_xlabel("battery energy spent (kJ)")
            axis.set_ylabel("RMS error" if kind == "curve" else "final RMS error")
            axis.grid(alpha=0.3)
            axis.legend(fontsize=7)
        for axis in list(axes.flat)[len(groups) :]:
            axis.set_visible(False)
        title = ("RMS error against battery energy (mean ± sd over seeds)" if kind == "curve"
                 else "Final RMS error against the energy each trial spent")  # fmt: skip
        figure.suptitle(title, x=0.01, ha="left", fontsize=11)
        path = out / f"{stem}.png"
        save_figure(figure, path, 110)
        written.append(path)
    return written


#: fig16's panels: (`PAIRED_METRICS` key, axis label, symmetric-log axis).
STRATEGY_PANELS: tuple[tuple[str, str, bool], ...] = (
    ("final_rms", "final RMS error", False),
    ("failed_legs", "failed legs per trial (symmetric log)", True),
)


def strategy_values(documents: list[dict[str, Any]], group: Callable[[dict[str, Any]], str],
                    order: Sequence[str]) -> dict[str, dict[tuple[str, str], dict[str, list[float]]]]:  # fmt: skip
    """fig16's data: {terrain group: {(strategy label, model): {panel key: one value per
    trial}}}, trials in seed order; a panel's key is left out where no trial has it
    (failed legs in grid mode) and a trial's unknown value is left out of its list."""
    readers = {metric.key: metric.read for metric in paired.PAIRED_METRICS}
    found: dict[str, dict[tuple[str, str], dict[str, list[float]]]] = {}
    for name, strategies in _inference_groups(documents, group, order).items():
        found[name] = {}
        for key, trials in strategies.items():
            trials = sorted(trials, key=lambda d: (d["seed"], d["_trial"]))
            values = {}
            for panel, _, _ in STRATEGY_PANELS:
                kept = finite_values([readers[panel](d) for d in trials])
                if kept:
                    values[panel] = kept
            found[name][key] = values
    return found


def _strategy_figure(values: dict[str, dict[tuple[str, str], dict[str, list[float]]]], path: Path) -> None:
    """fig16: one row per terrain group, one panel per `STRATEGY_PANELS` entry that any trial has."""
    from matplotlib.lines import Line2D

    panels = [p for p in STRATEGY_PANELS if any(p[0] in v for g in values.values() for v in g.values())]
    models = _ordered([m for g in values.values() for _, m in g], plugin_order("model"))
    colour = _model_colours(models)
    tallest = max(len(g) for g in values.values())
    figure = new_figure(5.4 * len(panels), (0.9 + 0.32 * tallest) * len(values))
    axes = figure.subplots(len(values), len(panels), squeeze=False)
    for row, (name, found) in zip(axes, values.items(), strict=True):
        strategies = _ordered([s for s, _ in found], label_order("strategy"))
        keys = sorted(found, key=lambda k: (strategies.index(k[0]), models.index(k[1])))
        for axis, (panel, label, symlog) in zip(row, panels, strict=True):
            for y, key in enumerate(keys):
                trials = np.asarray(found[key].get(panel, []), dtype=np.float64)
                if not len(trials):
                    continue
                jitter = np.linspace(-0.28, 0.28, len(trials)) if len(trials) > 1 else np.zeros(1)
                axis.scatter(trials, y + jitter, s=10, color=colour[key[1]], alpha=0.55, linewidths=0)
                axis.plot([trials.mean()] * 2, [y - 0.38, y + 0.38], color="black", lw=1.6)
                axis.plot(np.median(trials), y, marker="D", ms=4.5, mfc="white", mec="black", mew=0.9)
            axis.set_yticks(range(len(keys)),
                            [s if len(models) == 1 else f"{s} ({m.upper()})" for s, m in keys], fontsize=8)  # fmt: skip
            axis.set_ylim(len(keys) - 0.5, -0.5)
            if symlog:  # counts from 0 to the hundreds: zero and the tail both in view
                axis.set_xscale("symlog", linthresh=1.0)
                most = max((max(v[panel]) for v in found.values() if panel in v), default=0.0)
                axis.set_xlim(-0.3, max(most * 1.6, 2.0))
            axis.set_xlabel(label, fontsize=8)
            axis.set_title(name, fontsize=10, loc="left")
            axis.grid(axis="x", alpha=0.3, which="both")
            axis.set_axisbelow(True)
    handles = [Line2D([], [], color="black", lw=1.6, label="mean"),
               Line2D([], [], ls="", marker="D", mfc="white", mec="black", label="median")]  # fmt: skip
    handles += [
        Line2D([], [], ls="", marker="o", color=colour[m], label=f"a trial ({m.upper()})") for m in models
    ]
    figure.legend(handles=handles, loc="outside upper right", fontsize=8, ncol=len(handles), frameon=False)
    figure.suptitle("Every trial, per strategy and terrain group", x=0.01, ha="left", fontsize=11)
    save_figure(figure, path, 110)


#: What paired.md compares (`rover_sim.records.paired.PAIRED_METRICS`): (column, reader).
PAIRED_METRICS: tuple[tuple[str, Callable[[dict[str, Any]], float | None]], ...] = tuple(
    (metric.title, metric.read) for metric in paired.PAIRED_METRICS
)


def _manifest(folder: Path) -> dict[str, Any]:
    """``folder/campaign.json``'s contents, or an empty manifest without one (a comparison's
    folder of an older release, a folder of runs)."""
    try:
        manifest = json.loads((folder / "campaign.json").read_text())
        return manifest if isinstance(manifest, dict) else {}
    except (OSError, ValueError):
        return {}


def _trial_labels(folder: Path, key: str) -> dict[str, str]:
    """{trial id: its ``key`` label} from the manifest: "group" (its terrain group, else its
    environment label) or "strategy" (the campaign file's strategy label)."""
    entries = _manifest(folder).get("trials", [])
    try:
        return {e["id"]: e.get(key) or e["environment"] if key == "group" else e[key] for e in entries}
    except (KeyError, TypeError, AttributeError):
        return {}


def _primaries(folder: Path) -> list[paired.PrimaryComparison]:
    """The primary comparisons the campaign named (its manifest's ``primary``)."""
    try:
        return [paired.PrimaryComparison.from_dict(e) for e in _manifest(folder).get("primary", [])]
    except (KeyError, TypeError, AttributeError):
        return []


def _pairs(a_trials: list[dict[str, Any]], b_trials: list[dict[str, Any]],
           environment: Callable[[dict[str, Any]], str]) -> list[tuple[dict[str, Any], dict[str, Any]]]:  # fmt: skip
    """A's and B's trials matched by terrain realisation (the environment) and start seed."""
    by_key = {(environment(d), d["seed"]): d for d in b_trials}
    return [
        (d, by_key[(environment(d), d["seed"])]) for d in a_trials if (environment(d), d["seed"]) in by_key
    ]


def _differences(pairs: list[tuple[dict[str, Any], dict[str, Any]]],
                 read: Callable[[dict[str, Any]], float | None]) -> tuple[list[float], list[float], list[float]]:  # fmt: skip
    """(A − B per pair, A's values, B's values) over the pairs where both are known and finite."""
    diffs, a_values, b_values = [], [], []
    for x, y in pairs:
        a, b = read(x), read(y)
        if a is None or b is None or not (math.isfinite(a) and math.isfinite(b)):
            continue
        diffs.append(a - b)
        a_values.append(a)
        b_values.append(b)
    return diffs, a_values, b_values


def _descriptive(differences: Sequence[float]) -> str | None:
    """Why these pairs cannot be tested at `paired.ALPHA` (their smallest attainable p), or None."""
    smallest = paired.smallest_sign_flip_p(differences)
    if smallest < paired.ALPHA:
        return None
    tied = sum(d == 0.0 for d in differences)
    ties = f", {tied} of them tied" if tied else ""
    return f"descriptive ({len(differences)} pairs{ties}: smallest attainable p = {smallest:.3g})"


def _inference_groups(documents: list[dict[str, Any]], group: Callable[[dict[str, Any]], str],
                      order: Sequence[str], label: Callable[[dict[str, Any]], str] = strategy_label,
                      ) -> dict[str, dict[tuple[str, str], list[dict[str, Any]]]]:  # fmt: skip
    """{terrain group: {(strategy label, model): trials}}, groups in ``order``."""
    found: dict[str, dict[tuple[str, str], list[dict[str, Any]]]] = {}
    for name in _ordered([group(d) for d in documents], order):
        found[name] = {}
    for document in documents:
        found[group(document)].setdefault((label(document), document["model"]), []).append(document)
    return found


def _primary_section(documents: list[dict[str, Any]], primaries: list[paired.PrimaryComparison],
                     groups: dict[str, dict[tuple[str, str], list[dict[str, Any]]]],
                     environment: Callable[[dict[str, Any]], str]) -> list[str]:  # fmt: skip
    """paired.md's primary comparisons, Holm-corrected over the family they form."""
    metrics = {m.key: m for m in paired.PAIRED_METRICS}
    models_run = _ordered([d["model"] for d in documents], plugin_order("model"))
    hypotheses = []  # (comparison, group, model, differences, A's values, B's values, realisations)
    for comparison in primaries:
        for name in comparison.terrains or tuple(groups):
            for model in comparison.models or tuple(models_run):
                trials = groups.get(name, {})
                pairs = _pairs(trials.get((comparison.a, model), []), trials.get((comparison.b, model), []),
                               environment)  # fmt: skip
                read = metrics[comparison.metric].read if comparison.metric in metrics else (lambda d: None)
                diffs, a_values, b_values = _differences(pairs, read)
                realisations = len({environment(x) for x, _ in pairs})
                hypotheses.append((comparison, name, model, diffs, a_values, b_values, realisations))
    raw = [paired.sign_flip_p(h[3]) if h[3] else math.nan for h in hypotheses]
    adjusted = paired.holm_adjusted(raw)
    lines = [
        "## Primary comparisons (Holm-corrected)",
        "",
        f"The campaign names these comparisons as primary. Their {len(hypotheses)} "
        + ("test" if len(hypotheses) == 1 else "tests")
        + " (each comparison in each terrain group and model it covers) are one family, whose p-values "
        "Holm's step-down procedure adjusts (Holm 1979, Scand. J. Statist. 6, 65-70), holding the chance "
        f"of any false positive among them at {paired.ALPHA:g}. A test that could not be run (no pairs) "
        f"stays in the family with p = 1. A test whose pairs cannot reach p < {paired.ALPHA:g} is "
        "descriptive: its p is not shown, and it stays in the family. A / B is the ratio of the means; a "
        "target is kept when A's mean lies on the expected side (and within the target ratio) with a "
        f"Holm-adjusted p below {paired.ALPHA:g}.",
        "",
        "| comparison | terrains | model | pairs (realisations) | mean A | mean B | A / B | A − B | p (raw) "
        "| p (Holm) | expected | verdict |",
        "|" + "---|" * 12,
    ]
    for (comparison, name, model, diffs, a_values, b_values, realisations), p, p_holm in zip(
        hypotheses, raw, adjusted, strict=True
    ):
        expected = "—"
        if comparison.direction is not None:
            sign = "<" if comparison.direction == "less" else ">"
            expected = f"A {sign} B" + (f", A / B {'≤' if sign == '<' else '≥'} {comparison.target_ratio:g}"
                                        if comparison.target_ratio is not None else "")  # fmt: skip
        if not diffs:
            cells = ["0", "—", "—", "—", "—", "not run (no pairs)", f"{p_holm:.3g}", expected, "missed"]
        else:
            mean_a, mean_b = float(np.mean(a_values)), float(np.mean(b_values))
            ratio = f"{mean_a / mean_b:.3g}" if mean_b != 0 else "—"
            descriptive = _descriptive(diffs)
            verdict = comparison.verdict(mean_a, mean_b, p_holm) if descriptive is None else "descriptive"
            cells = [f"{len(diffs)} ({realisations})", f"{mean_a:.4g}", f"{mean_b:.4g}", ratio,
                     f"{np.mean(diffs):+.3g}", descriptive or f"{p:.3g}",
                     "—" if descriptive else f"{p_holm:.3g}", expected, verdict]  # fmt: skip
        lines.append(f"| {comparison.name} | {name} | {model.upper()} | " + " | ".join(cells) + " |")
    return lines + [""]


def _paired_table(documents: list[dict[str, Any]], environment: Callable[[dict[str, Any]], str],
                  order: Sequence[str], group: Callable[[dict[str, Any]], str] | None = None,
                  primaries: Sequence[paired.PrimaryComparison] = (),
                  label: Callable[[dict[str, Any]], str] = strategy_label) -> str:  # fmt: skip
    """paired.md: the primary comparisons, Holm-corrected, then every pair of strategies
    with the same model, per terrain group, as exploratory tests (see `rover_sim.records.paired`).

    ``order``: the terrain groups' order; ``label``: the strategy labels the primary
    comparisons name (the campaign file's).
    """
    group = group or environment
    groups = _inference_groups(documents, group, order)
    realisations = {name: sorted({environment(d) for trials in g.values() for d in trials})
                    for name, g in groups.items()}  # fmt: skip
    several = {name: found for name, found in realisations.items() if len(found) > 1}
    scope = (
        "The inference covers starts and terrains: "
        + "; ".join(
            f"{name} holds {len(found)} realisations ({', '.join(found)})" for name, found in several.items()
        )
        + ". Other terrain groups hold one realisation, and their inference covers starts only."
        if several
        else "Each terrain group holds one realisation, so the inference covers starts (seeds), not terrains."
    )
    lines = [
        "# Paired comparisons",
        "",
        "Trials are paired by terrain realisation and start seed: the same model on the same realisation of a "
        "terrain from the same start. " + scope + " The test is the exact two-sided sign-flip (permutation) "
        "test of the mean paired difference; with k pairs whose difference is not zero its smallest "
        "attainable p is 2 / 2^k (0.25 for 3, 0.0625 for 5, 0.031 for 6).",
        "",
    ]
    if primaries:
        by_label = _inference_groups(documents, group, order, label)
        lines += _primary_section(documents, list(primaries), by_label, environment)
    lines += [
        "## Exploratory comparisons (no correction)" if primaries else "## Exploratory comparisons",
        "",
        "Every pair of strategies run with the same model in the same terrain group: the mean of A − B over "
        "the pairs both ran and the raw p of its test. These tests are exploratory: no correction for "
        "multiplicity is claimed for them"
        + (
            ", the primary comparisons above included"
            if primaries
            else " (the campaign named no primary comparisons)"
        )
        + f'. A cell whose pairs cannot reach p < {paired.ALPHA:g} says "descriptive" instead of a p.',
        "",
        "| terrains | model | A | B | pairs | "
        + " | ".join(f"{name}: A − B | p" for name, _ in PAIRED_METRICS)
        + " |",
        "|" + "---|" * (5 + 2 * len(PAIRED_METRICS)),
    ]
    for name, found in groups.items():
        strategies = _ordered([s for s, _ in found], label_order("strategy"))
        models = _ordered([m for _, m in found], plugin_order("model"))
        for model in models:
            for i, a in enumerate(strategies):
                for b in strategies[i + 1 :]:
                    if (a, model) not in found or (b, model) not in found:
                        continue
                    pairs = _pairs(found[(a, model)], found[(b, model)], environment)
                    if not pairs:
                        continue
                    cells = []
                    for _, read in PAIRED_METRICS:
                        differences, _, _ = _differences(pairs, read)
                        if not differences:
                            cells += ["—", "—"]
                            continue
                        descriptive = _descriptive(differences)
                        p = descriptive or f"{paired.sign_flip_p(differences):.3g}"
                        cells += [f"{np.mean(differences):+.3g}", p]
                    lines.append(
                        f"| {name} | {model.upper()} | {a} | {b} | {len(pairs)} | " + " | ".join(cells) + " |"
                    )
    return "\n".join(lines) + "\n"


def _write_csv(path: Path, header: list[str], lines: list[list[Any]]) -> None:
    with atomic_path(path, suffix=".csv") as tmp, open(tmp, "w", newline="") as stream:
        writer = csv.writer(stream)
        writer.writerow(header)
        writer.writerows(lines)


def _number(value: float | None) -> str:
    return "" if value is None or not math.isfinite(value) else f"{value:.6g}"


def _budget_cells(run: MetricsDocument) -> list[str]:
    """trials.csv's cells of the error over the budget and on rough and smooth ground."""
    over, rough = run.rms_over_budget, run.rms_by_roughness
    cells = ["", "", "", "", "", "", "", ""] if over is None else [
        over.spent or "", _number(over.budget), _number(over.prior_rms), _number(over.mean_rms),
        _number(over.rms_at_25_percent), _number(over.rms_at_50_percent), _number(over.rms_at_75_percent),
        _number(over.rms_at_100_percent),
    ]  # fmt: skip
    return cells + (["", ""] if rough is None else [_number(rough.rough_rms), _number(rough.smooth_rms)])


def write_campaign_report(folder: str | Path, *, figures: bool = True) -> dict[str, Any]:
    """Write ``folder/report/`` (see the module docstring); returns its paths and rows."""
    folder = Path(folder)
    documents, environments = load_results(folder)

    def environment(document: dict[str, Any]) -> str:
        return environments[id(document)]

    order = _environment_order(folder, [environment(d) for d in documents])
    groups, labels = _trial_labels(folder, "group"), _trial_labels(folder, "strategy")

    def group(document: dict[str, Any]) -> str:
        return groups.get(document["_trial"]) or environment(document)

    group_order = list(dict.fromkeys(group(d) for e in order for d in documents if environment(d) == e))
    rows = summarise(documents, environment=environment, order=label_order("strategy"))
    rows.sort(key=lambda r: order.index(r["terrain"]))  # stable: strategies and models keep their order
    out = folder / "report"
    out.mkdir(exist_ok=True)
    written: dict[str, Any] = {
        "rows": rows,
        "trials": len(documents),
        "figures": [],
        "by_strategy": strategy_values(documents, group, group_order),
    }
    header = ["environment", "model", "strategy", "trials", "converged"]
    for name, _ in SUMMARY_METRICS:
        header += [f"{name}_mean", f"{name}_sd", f"{name}_n"]
    lines = []
    for row in rows:
        line: list[Any] = [row["terrain"], row["model"], row["strategy"], row["trials"], row["converged"]]
        for _, key in SUMMARY_METRICS:
            mean, sd, count = _stats(row.get(key, []))
            line += [_number(mean), _number(sd), count]
        lines.append(line)
    _write_csv(out / "summary.csv", header, lines)
    trial_header = ["trial", "environment", "terrain", "model", "strategy", "seed", "mode", "noise_variance",
                    "samples", "converged", "fit_s_per_sample", "final_rms", "rms_at_convergence",
                    "samples_to_convergence", "grid_distance_to_convergence_m", "physical_distance_to_convergence_m",
                    "min_location_error_m", "grid_distance_m", "physical_distance_m", "waypoints_reached",
                    "energy_j", "battery_energy_j", "mission_time_s", "energy_to_convergence_j", "rms_energy_area",
                    "failed_legs_per_km", "ended_by", "wall_s", "budget_spent", "budget", "prior_rms",
                    "mean_rms_over_budget", "rms_at_25_percent", "rms_at_50_percent", "rms_at_75_percent",
                    "rms_at_100_percent", "rough_rms", "smooth_rms"]  # fmt: skip
    trial_lines = []
    for d in sorted(documents, key=lambda d: d["_trial"]):
        run = MetricsDocument.from_json(d)
        convergence, physics, spent = run.convergence, run.physics, run.spent
        fits = finite_values(run.fit_seconds)
        rms = finite_values(run.rms)
        trial_lines.append([
            d["_trial"], environment(d), run.terrain, run.model, strategy_label(d), run.seed, run.mode,
            run.noise_variance, len(run.samples), convergence.converged,
            _number(float(np.mean(fits)) if fits else None), _number(rms[-1] if rms else None),
            _number(convergence.rms), "" if convergence.index is None else convergence.index + 1,
            _number(convergence.grid_distance_m),
            _number(convergence.physics and convergence.physics.physical_distance_m),
            _number(run.min_location_error_m), _number(run.grid_distance_m[-1]),
            _number(physics.physical_distance_m[-1]) if physics else "",
            physics.waypoints_reached if physics else "", _number(physics.energy_j[-1]) if physics else "",
            _number(spent and spent.battery_energy_j), _number(spent and spent.mission_time_s),
            _number(convergence.spent and convergence.spent.energy_j), _number(spent and spent.rms_energy_auc),
            _number(spent and spent.failed_legs_per_km), run.ended_by,
            _number(run.wall_seconds), *_budget_cells(run),
        ])  # fmt: skip
    _write_csv(out / "trials.csv", trial_header, trial_lines)
    modes = sorted({d["mode"] for d in documents})
    text = [
        f"# Campaign report: {folder.name}",
        "",
        f"{len(documents)} finished trials, {', '.join(modes)} mode. Mean ± sd over trials; convergence "
        "columns (RMS e_c, samples i_c, d_c) cover converged trials only. Distances and e_min are in the "
        "paper's units (metres / metres per terrain unit).",
        "",
        markdown_table(rows),
        "",
    ]
    if figures:
        for stem, key, title, ylabel, log, physical_key in FIGURES:
            path = out / f"{stem}.png"
            _bar_figure(rows, key, title, ylabel, log, physical_key, path, order)
            written["figures"].append(path)
        path = out / "fig09_training_time_per_sample.png"
        shown = _training_time_figure(documents, environment, path)
        written["figures"].insert(1, path)
        if all(MetricsDocument.from_json(d).spent is not None for d in documents):
            written["figures"] += _energy_figures(documents, environment, order, out)
        path = out / "fig16_by_strategy.png"
        _strategy_figure(written["by_strategy"], path)
        written["figures"].append(path)
        text += ["## Figures", ""]
        captions = {p.name: p.stem.split("_", 1)[1].replace("_", " ") for p in written["figures"]}
        captions["fig09_training_time_per_sample.png"] += f" ({shown})"
        text += [f"- [{caption}]({name})" for name, caption in captions.items()] + [""]
    write_text_atomic(out / "summary.md", "\n".join(text))
    paired_md = _paired_table(
        documents, environment, group_order, group=group, primaries=_primaries(folder),
        label=lambda d: labels.get(d["_trial"]) or strategy_label(d),
    )  # fmt: skip
    write_text_atomic(out / "paired.md", paired_md)
    written["paired_md"] = out / "paired.md"
    written["summary_md"] = out / "summary.md"
    written["summary_csv"] = out / "summary.csv"
    written["trials_csv"] = out / "trials.csv"
    return written
