#!/usr/bin/env python3
"""Reproduce the paper's grid-mode comparison and print its metrics as a table.

GP and BNN x {snake, spiral, AL-nn, AL-local, AL-global} on the noiseless parabola and
Townsend, 3 seeds each, as in Table 2 of Akins & Zhu. The trials run as a campaign
(`rover_sim.runs.campaign`: worker processes, BNN trials in lockstep groups) into
``--out``/trials/; a finished trial is read, not rerun, so an interrupted reproduction
resumes where it stopped.

The paper's BNN schedule is 10,000 Adam iterations per sample; ``--bnn-iterations`` takes
fewer to fit in a session, and the table states the number used.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

STRATEGIES = {
    "SB snake": ("snake", None),
    "SB spiral": ("spiral", None),
    "AL-nn": ("active", "nn"),
    "AL-local": ("active", "local"),
    "AL-global": ("active", "global"),
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--terrains", default="parabola,townsend")
    parser.add_argument("--models", default="gp,bnn")
    parser.add_argument("--strategies", default=",".join(STRATEGIES), help=f"from: {', '.join(STRATEGIES)}")
    parser.add_argument("--seeds", default="0,1,2")
    parser.add_argument("--samples", type=int, help="samples per trial (default: the paper's count)")
    parser.add_argument(
        "--bnn-iterations", type=int, default=1000, help="Adam iterations per sample (paper: 10000)"
    )
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", default="runs/reproduce-paper", help="folder for the trials' run folders")
    parser.add_argument(
        "--smoke", action="store_true", help="a tiny version: 16 samples, 1 seed, 50 BNN iterations"
    )
    args = parser.parse_args(argv)

    if args.smoke:
        args.samples, args.seeds, args.bnn_iterations = 16, "0", 50
    labels = [s.strip() for s in args.strategies.split(",") if s.strip()]
    unknown = [s for s in labels if s not in STRATEGIES]
    if unknown:
        print(
            f"reproduce_paper: unknown strategy {unknown[0]!r}; expected one of {', '.join(STRATEGIES)}",
            file=sys.stderr,
        )
        return 2
    if args.bnn_iterations < 1 or args.workers < 1:
        print("reproduce_paper: --bnn-iterations and --workers must be >= 1", file=sys.stderr)
        return 2
    from rover_sim.runs.campaign import Trial, run_campaign
    from rover_sim.runs.options import RunConfig

    out = Path(args.out)
    trials = []
    for terrain in args.terrains.split(","):
        for model in args.models.split(","):
            for label in labels:
                strategy, horizon = STRATEGIES[label]
                for seed in (int(s) for s in args.seeds.split(",")):
                    # Settings are in the trial's name, so a resumed run never reuses other settings.
                    tag = f"{model}{args.bnn_iterations}" if model == "bnn" else model
                    name = f"{terrain}-{tag}-{label.replace(' ', '-')}-n{args.samples or 'paper'}-seed{seed}"
                    config = RunConfig(
                        terrain=terrain,
                        model=model,
                        strategy=strategy,
                        horizon=horizon,
                        seed=seed,
                        samples=args.samples,
                        model_options={"iterations": args.bnn_iterations} if model == "bnn" else {},
                        mode="grid",
                    )
                    trials.append(Trial(name, config, terrain, label))
    print(
        f"reproducing the paper in grid mode: {len(trials)} trials, {args.workers} worker(s), "
        f"BNN iterations per sample = {args.bnn_iterations} (paper: 10000)",
        file=sys.stderr,
        flush=True,
    )
    outcome = run_campaign(trials, out, workers=args.workers)
    if outcome["failed"] or outcome["earlier_failed"]:
        failed = outcome["failed"] + outcome["earlier_failed"]
        print(
            f"reproduce_paper: {len(failed)} trial(s) failed, e.g. {failed[0]}; see {out / 'trials'}/*.failed.json",
            file=sys.stderr,
        )
        return 1
    documents = [json.loads((out / "trials" / t.id / "metrics.json").read_text()) for t in trials]
    from rover_sim.records.tables import markdown_table, summarise

    rows = summarise(documents, order=list(STRATEGIES))
    text = (
        f"Grid mode, noiseless, {len(args.seeds.split(','))} seed(s); BNN iterations per sample: "
        f"{args.bnn_iterations} (paper: 10000). Distances and e_min in the paper's units; "
        "mean ± sd over trials; e_c, i_c and d_c over converged trials only.\n\n" + markdown_table(rows)
    )
    print(text)
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(text + "\n")
    (out / "table.json").write_text(json.dumps(rows, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
