#!/usr/bin/env python3
"""Does a seed give the same bits on another vendor's CPU? A check under CPU emulation.

The exact numerical mode (`models.numerics`) promises the same results on every x86-64
machine. A test can only run on the machine it is given, so this script runs one probe
natively and again under QEMU's user-mode emulator (``qemu-x86_64``, Debian's
``qemu-user``) with the CPUID of other processors: an Intel Haswell (``GenuineIntel``,
AVX2 and FMA, where MKL takes its Intel kernels) and an AMD EPYC Rome (``AuthenticAMD``).
QEMU 7's emulator runs AVX2 but not AVX-512, so an AVX-512 Intel machine cannot be
emulated; in the exact mode it runs the same code as the Haswell (MKL's ``COMPATIBLE``
branch is SSE2 on every CPU, and torch's kernels are pinned to AVX2).

The probe, in the mode that ``ROVER_SIM_NUMERICS`` selects: a BNN fit and its MC-dropout
prediction (the model whose results were CPU-dependent), a float32 and a float64 matrix
product, and a Cholesky factorisation; it prints a hash of each result's bytes.

    python scripts/check_numerics.py                      # exact mode, Intel and AMD CPU models
    python scripts/check_numerics.py --mode fast          # the library defaults: expect differences
    python scripts/check_numerics.py --json result.json

Exit status 0 when every emulated CPU gives the native bits in the exact mode (in the fast
mode the differences are only reported), 1 when one differs, 2 without an emulator.
An emulated probe takes about a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
#: QEMU CPU models: an Intel and an AMD with AVX2 and FMA (what TCG emulates in QEMU 7.2).
CPU_MODELS = ("Haswell-v4", "EPYC-Rome-v2")
#: What the probe computes.
PARTS = ("bnn", "sgemm", "dgemm", "cholesky")


def probe(iterations: int) -> dict[str, object]:
    """Hashes of the probe's results in this process's numerical mode."""
    import numpy as np
    import torch  # importing torch runs no arithmetic: `models` still sets the mode in time

    from models import numerics
    from models.bnn import BNNModel

    def digest(*arrays: np.ndarray) -> str:
        return hashlib.sha256(b"".join(np.ascontiguousarray(a).tobytes() for a in arrays)).hexdigest()[:16]

    rng = np.random.default_rng(0)
    X = rng.uniform(-3.0, 3.0, (60, 2))
    y = np.sin(X[:, 0]) * np.cos(X[:, 1])
    network = BNNModel(seed=1, iterations=iterations, mc_samples=50)
    network.fit(X, y)
    mean, variance = network.predict(rng.uniform(-3.0, 3.0, (121, 2)))
    single = torch.from_numpy(rng.standard_normal((200, 200)).astype(np.float32))
    double = torch.from_numpy(rng.standard_normal((200, 200)))
    spd = double @ double.T + 200.0 * torch.eye(200, dtype=torch.float64)
    return {
        "numerics": numerics.current().as_dict(),
        "bnn": digest(network._params.numpy(), mean, variance),
        "sgemm": digest((single @ single).numpy()),
        "dgemm": digest((double @ double).numpy()),
        "cholesky": digest(torch.linalg.cholesky(spd).numpy()),
    }


def emulator() -> str | None:
    return shutil.which("qemu-x86_64") or shutil.which("qemu-x86_64-static")


def run_probe(mode: str, iterations: int, cpu: str | None) -> dict[str, object]:
    """The probe in a fresh process (natively, or emulating QEMU CPU model `cpu`)."""
    command = [sys.executable, str(Path(__file__).resolve()), "--probe", "--iterations", str(iterations)]
    if cpu is not None:
        qemu = emulator()
        assert qemu is not None
        command = [qemu, "-cpu", cpu, *command]
    from models.numerics import environment_for

    environment = dict(environment_for(mode), PYTHONPATH=str(ROOT))
    started = time.perf_counter()
    done = subprocess.run(command, env=environment, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the probe failed on {cpu or 'this CPU'}: {done.stderr.strip()[-2000:]}")
    result = json.loads(done.stdout.strip().splitlines()[-1])
    result["seconds"] = round(time.perf_counter() - started, 1)
    return result


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument(
        "--mode", choices=("exact", "fast"), default="exact", help="numerical mode (default exact)"
    )
    parser.add_argument("--cpus", default=",".join(CPU_MODELS), help="QEMU CPU models, comma-separated")
    parser.add_argument("--iterations", type=int, default=300, help="Adam steps of the BNN fit (default 300)")
    parser.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    parser.add_argument("--probe", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.probe:
        print(json.dumps(probe(args.iterations)))
        return 0
    if args.iterations < 1:
        print(f"check_numerics: --iterations must be >= 1, got {args.iterations}", file=sys.stderr)
        return 2
    if emulator() is None:
        print("check_numerics: no qemu-x86_64 (Debian: apt install qemu-user)", file=sys.stderr)
        return 2
    cpus = [cpu.strip() for cpu in args.cpus.split(",") if cpu.strip()]
    native = run_probe(args.mode, args.iterations, None)
    results = {"native": native}
    print(
        f"{'native':>14}: "
        + " ".join(f"{part} {native[part]}" for part in PARTS)
        + f"  ({native['seconds']} s)"
    )
    for cpu in cpus:
        emulated = run_probe(args.mode, args.iterations, cpu)
        results[cpu] = emulated
        same = [part for part in PARTS if emulated[part] == native[part]]
        print(
            f"{cpu:>14}: " + " ".join(f"{part} {emulated[part]}" for part in PARTS)
            + f"  ({emulated['seconds']} s; the same as native: {', '.join(same) or 'none'})",
        )  # fmt: skip
    differing = {cpu: [p for p in PARTS if results[cpu][p] != native[p]] for cpu in cpus}
    differing = {cpu: parts for cpu, parts in differing.items() if parts}
    summary = {"mode": args.mode, "results": results, "differing": differing, "all_equal": not differing}
    if args.json:
        Path(args.json).write_text(json.dumps(summary, indent=1) + "\n")
    print(
        f"{args.mode} mode: "
        + ("every CPU gives the same bits" if not differing else f"differences: {differing}")
    )
    return 1 if differing and args.mode == "exact" else 0


if __name__ == "__main__":
    sys.exit(main())
