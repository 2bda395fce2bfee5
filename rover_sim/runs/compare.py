"""Compare strategies fairly: same terrain, same start cell, same seeds, same noise draws.

The start cell and the noise on the i-th sample depend on the seed alone (see
`rover_sim.episode.run_episode`), so swapping the strategy changes nothing else. A
comparison runs as a campaign does (`rover_sim.runs.campaign`): its trials in worker
processes, with one progress bar over all of them, into ``OUT/trials/``; running the same
command again resumes it, and ``rover-sim report OUT`` draws the campaign figures.
"""

from __future__ import annotations

import dataclasses
import json
import re
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.files import write_json_atomic, write_text_atomic
from rover_sim.records.tables import markdown_table, strategy_label, summarise
from rover_sim.registry import make_strategy, options_of
from rover_sim.runs.campaign import Trial, run_campaign
from rover_sim.runs.campaign.spec import preflight
from rover_sim.runs.options import RunConfig

__all__ = ["compare", "comparison_trials", "COMPARISON_FILES"]

#: What a comparison writes beside its trials folder.
COMPARISON_FILES = ("comparison.md", "comparison.json", "comparison.png", "campaign.json", "campaign.md")


def _trial_id(model: str, label: str, seed: int) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", f"{model}-{label}-seed{seed}").strip("-")


def comparison_trials(
    base: RunConfig, *, strategies: Sequence[str], models: Sequence[str], seeds: Sequence[int]
) -> list[Trial]:
    """One trial per seed × model × strategy on ``base``'s terrain and settings."""
    if not strategies or not models or not seeds:
        raise UserError("compare needs at least one strategy, one model and one seed")
    if len(set(strategies)) != len(strategies):
        raise UserError(f"a strategy is listed twice in {list(strategies)}")
    environment = base.terrain if base.dem is None else Path(base.dem).stem
    # Each strategy's options as its run will record them, for its label (AL-local, ...).
    labels = {s: options_of(make_strategy(s, **base.resolved_strategy_options)) for s in strategies}
    trials = []
    for seed in seeds:
        for model in models:
            for strategy in strategies:
                config = dataclasses.replace(base, strategy=strategy, model=model, seed=seed)
                label = strategy_label({"strategy": strategy, "strategy_options": labels[strategy]})
                trials.append(Trial(_trial_id(model, label, seed), config, environment, label))
    return trials


def compare(
    base: RunConfig,
    *,
    strategies: Sequence[str],
    models: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    overwrite: bool = False,
    quiet: bool = False,
    workers: int | None = None,
) -> tuple[list[dict[str, Any]], str, dict[str, list[str]]]:
    """Run every strategy × model × seed on ``base``'s terrain and settings.

    Each trial writes its run folder under ``out/trials`` (with its video and figures only
    when ``base.render``); the comparison goes to ``out/comparison.md``,
    ``out/comparison.json`` and ``out/comparison.png``. Finished trials of an earlier run into ``out`` are kept unless
    ``overwrite``. Returns the summary rows, the Markdown table and the campaign outcome
    (trial ids by ``finished``, ``skipped``, ``failed``, ``earlier_failed``).

    Raises:
        UserError: bad names, options or counts, before any trial runs.
    """
    trials = comparison_trials(base, strategies=strategies, models=models, seeds=seeds)
    for trial in trials:
        trial.config.validate()
    preflight(trials, "compare")
    if out.exists() and not out.is_dir():
        raise UserError(f"output path {str(out)!r} exists and is not a folder")
    if overwrite:
        shutil.rmtree(out / "trials", ignore_errors=True)
        for name in COMPARISON_FILES:
            (out / name).unlink(missing_ok=True)
    outcome = run_campaign(trials, out, workers=workers, progress=not quiet)
    finished = [trial for trial in trials if (out / "trials" / trial.id / "metrics.json").exists()]
    if not finished:
        return [], "no finished trials", outcome
    documents = [json.loads((out / "trials" / trial.id / "metrics.json").read_text()) for trial in finished]
    labels = [trial.strategy_label for trial in finished]
    rows = summarise(documents, order=list(dict.fromkeys(labels)))
    text = markdown_table(rows)
    write_text_atomic(
        out / "comparison.md",
        f"{documents[0]['terrain']}, {documents[0]['mode']} mode, seeds {list(seeds)}; distances and e_min in "
        "the paper's units (metres / metres per unit), mean ± sd over seeds.\n\n" + text + "\n",
    )
    write_json_atomic(out / "comparison.json", {"rows": rows})
    from rover_sim.records.figures import comparison_figure  # matplotlib, only once there is a table

    comparison_figure(documents, labels, out / "comparison.png")
    return rows, text, outcome
