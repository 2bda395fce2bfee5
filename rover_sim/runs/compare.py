"""Compare strategies fairly: same terrain, same start cell, same seeds, same noise draws.

The start cell and the noise on the i-th sample depend on the seed alone (see
`rover_sim.episode.run_episode`), so swapping the strategy changes nothing else.
"""

from __future__ import annotations

import dataclasses
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from rover_sim.errors import UserError
from rover_sim.files import write_json_atomic
from rover_sim.records.tables import markdown_table, strategy_label, summarise
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute

__all__ = ["compare"]


def _folder_name(model: str, label: str, seed: int) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "-", f"{model}-{label}-seed{seed}").strip("-")


def compare(
    base: RunConfig,
    *,
    strategies: Sequence[str],
    models: Sequence[str],
    seeds: Sequence[int],
    out: Path,
    overwrite: bool = False,
    quiet: bool = False,
) -> tuple[list[dict[str, Any]], str]:
    """Run every strategy × model × seed on ``base``'s terrain and settings.

    Each trial writes its run folder under ``out``; the comparison goes to
    ``out/comparison.md``, ``out/comparison.json`` and (unless rendering is off)
    ``out/comparison.png``. Returns the summary rows and the Markdown table.
    """
    if not strategies or not models or not seeds:
        raise UserError("compare needs at least one strategy, one model and one seed")
    if len(set(strategies)) != len(strategies):
        raise UserError(f"a strategy is listed twice in {list(strategies)}")
    out.mkdir(parents=True, exist_ok=True)
    documents: list[dict[str, Any]] = []
    total = len(strategies) * len(models) * len(seeds)
    done = 0
    for seed in seeds:
        for model in models:
            for strategy in strategies:
                config = dataclasses.replace(base, strategy=strategy, model=model, seed=seed)
                probe = {"strategy": strategy, "strategy_options": {"horizon": base.horizon or "local"}}
                folder = out / _folder_name(model, strategy_label(probe), seed)
                document = execute(config, folder, overwrite=overwrite)
                documents.append(document)
                done += 1
                if not quiet:
                    print(
                        f"[{done}/{total}] {model} {strategy} seed {seed}: {folder}",
                        file=sys.stderr,
                        flush=True,
                    )
    labels = [strategy_label(d) for d in documents]
    rows = summarise(documents, order=list(dict.fromkeys(labels)))
    text = markdown_table(rows)
    (out / "comparison.md").write_text(
        f"{documents[0]['terrain']}, {documents[0]['mode']} mode, seeds {list(seeds)}; distances and e_min in "
        "the paper's units (metres / metres per unit), mean ± sd over seeds.\n\n" + text + "\n"
    )
    write_json_atomic(out / "comparison.json", {"rows": rows})
    if base.render:
        from rover_sim.records.figures import comparison_figure

        comparison_figure(documents, labels, out / "comparison.png")
    return rows, text
