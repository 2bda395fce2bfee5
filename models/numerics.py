"""One numerical mode for the models' arithmetic, so that a seed gives the same numbers on
every x86-64 machine, Intel or AMD, with or without AVX-512.

Why a mode is needed. torch's CPU kernels are chosen by the processor they run on:

* MKL, torch's BLAS on x86-64, dispatches its matrix products to code tuned for the CPU
  (AVX-512 on recent Intel Xeons, AVX2 kernels of its own on AMD). The kernels sum in
  different orders, so a float32 product differs in its last bits, and the BNN's 10,000
  Adam steps carry that to the seventh or eighth digit of its predictions.
* ATen's element-wise and reduction kernels are compiled once per vector width and picked
  at the first call (``torch.backends.cpu.get_cpu_capability()``). The width decides which
  elements fall into a loop's scalar tail, which rounds differently from the vector body.
* How many threads split a tensor moves those tails too, and MKL's reproducibility
  guarantees hold for a fixed thread count only.

The ``exact`` mode (the default) removes all three:

* MKL's Conditional Numerical Reproducibility branch ``COMPATIBLE`` (SSE2 without the
  approximate ``rcpps``/``rsqrtps`` instructions). It is the one branch that Intel
  documents to give the same results on Intel and non-Intel processors alike: the
  oneMKL Developer Guide, "Specifying Code Branches" and "Getting Started with Conditional
  Numerical Reproducibility" (branches other than AUTO and COMPATIBLE are for Intel CPUs;
  on others MKL silently falls back to AUTO, whose kernels are the CPU's own).
* ATen's AVX2 kernels (``ATEN_CPU_CAPABILITY=avx2``), so that an AVX-512 machine runs the
  same vector code, tails included, as an AVX2 one. Plain IEEE arithmetic and the same
  instructions give the same bits on every vendor's AVX2 (no approximate reciprocals are
  used by these kernels).
* One intra-op thread for the BNN's training and prediction (`model_threads`), whatever
  the machine's core count or ``torch.set_num_threads``.

Both library settings must be in place before torch's first matrix product and first
dispatched kernel: they are read once per process. Importing `models` (which `rover_sim`
does first) sets them in the environment, which child processes (campaign workers, Ray
tasks) inherit. Code that runs torch arithmetic before importing `models` gets the
library defaults; `current()` says so (``in_force`` False, with the reason), a BNN fit
warns once, and every run's ``metrics.json`` records it.

``ROVER_SIM_NUMERICS=fast`` trades the equality between machines for speed: MKL keeps the
CPU's own kernels in its reproducible mode (branch ``AUTO``: "fixed cache sizes,
deterministic reductions and static scheduling"), torch its own vector width, and the BNN
still trains on one thread. A seed then gives the same bits on one machine, alone or in
lockstep, on any thread count, but other CPUs differ in the last digits. (Without MKL's
reproducible mode at all, networks trained in lockstep do not match their lone fits on
AMD CPUs.) On other architectures (aarch64: Linux ARM, Apple silicon) there is no MKL; both
modes pin the BNN's threads, so a seed gives the same bits on one machine, and its results
differ from the x86-64 ones in about the seventh significant digit.

``rover-sim numerics`` prints the CPU, its vector extensions, the BLAS and the mode.
"""

from __future__ import annotations

import contextlib
import ctypes
import dataclasses
import os
import platform
import re
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = [
    "MODES",
    "MODE_VARIABLE",
    "Numerics",
    "configure",
    "current",
    "describe_machine",
    "environment_for",
    "model_threads",
    "setting_error",
    "warn_if_not_in_force",
]

#: The environment variable that chooses the mode, and its values (the first is the default).
MODE_VARIABLE = "ROVER_SIM_NUMERICS"
MODES = ("exact", "fast")

#: The modes' settings: MKL's reproducibility branch (x86-64), torch's vector kernels (the
#: exact mode's; the fast mode keeps the CPU's), and the BNN's threads.
MKL_BRANCHES = {"exact": "COMPATIBLE", "fast": "AUTO"}
ATEN_CAPABILITY = "avx2"
MODEL_THREADS = 1

#: MKL's CNR branch codes (mkl_cbwr.h), as `mkl_cbwr_get(MKL_CBWR_BRANCH)` returns them.
_MKL_CBWR_BRANCH = 1
_MKL_BRANCH_NAMES = {
    0: "OFF", 1: "OFF", 2: "AUTO", 3: "COMPATIBLE", 4: "SSE2", 6: "SSSE3", 7: "SSE4_1", 8: "SSE4_2",
    9: "AVX", 10: "AVX2", 11: "AVX512_MIC", 12: "AVX512", 13: "AVX512_MIC_E1", 14: "AVX512_E1",
}  # fmt: skip
_MKL_STRICT = 0x10000

#: The vector extensions worth naming when saying where a run ran (Linux /proc/cpuinfo flags).
_VECTOR_FLAGS = (
    "sse2", "sse4_2", "avx", "avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_vnni",
    "avx512_bf16", "amx_tile", "asimd", "sve", "sve2",
)  # fmt: skip

_X86_64 = {"x86_64", "amd64"}


def _mode() -> str:
    value = os.environ.get(MODE_VARIABLE, MODES[0]).strip().lower() or MODES[0]
    return value if value in MODES else MODES[0]  # a bad value is reported, the safe mode kept


def setting_error() -> str | None:
    """A message naming a bad ``ROVER_SIM_NUMERICS`` value and the accepted ones, or None."""
    raw = os.environ.get(MODE_VARIABLE)
    if raw is None or raw.strip().lower() in (*MODES, ""):
        return None
    return f"{MODE_VARIABLE}={raw!r} is not a numerical mode; use one of: {', '.join(MODES)} (default {MODES[0]})"


def _cpuinfo(keys: tuple[str, ...]) -> str | None:
    """The first non-empty value of any of ``keys`` in Linux's /proc/cpuinfo, or None."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return None
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() in keys and value.strip():
            return value.strip()
    return None


def _cpu_flags() -> set[str]:
    return set((_cpuinfo(("flags", "Features")) or "").split())


def _is_x86_64() -> bool:
    return platform.machine().lower() in _X86_64


#: The library variables `configure` sets: a child process in another mode must not inherit them.
LIBRARY_VARIABLES = ("MKL_CBWR", "ATEN_CPU_CAPABILITY")


def environment_for(mode: str) -> dict[str, str]:
    """The environment for a child process in numerical mode ``mode``: this process's,
    without the library variables of its own mode (the child's import of `models` sets
    its mode's again), and ``ROVER_SIM_NUMERICS`` set to ``mode``."""
    environment = {k: v for k, v in os.environ.items() if k not in LIBRARY_VARIABLES}
    environment[MODE_VARIABLE] = mode
    return environment


def configure() -> None:
    """Put the mode's library settings in the environment, for this process's first torch
    arithmetic and for every child process. Imports nothing; safe to call again."""
    mode = _mode()
    if not _is_x86_64():
        return
    os.environ["MKL_CBWR"] = MKL_BRANCHES[mode]
    if mode != "exact":
        return
    flags = _cpu_flags()
    # Without /proc/cpuinfo (not Linux) the capability is left to torch, and `current`
    # reports whether it is the one the mode needs. ATen would run AVX2 code on a CPU
    # without it if told to, so it is only told where the CPU has it.
    if {"avx2", "fma"} <= flags:
        os.environ["ATEN_CPU_CAPABILITY"] = ATEN_CAPABILITY


@dataclasses.dataclass(frozen=True)
class Numerics:
    """The numerical mode this process computes in (``metrics.json``'s ``numerics``)."""

    mode: str
    #: ``platform.machine()``: exact results are shared by machines of one architecture.
    architecture: str
    #: torch's BLAS, e.g. "MKL 2024.2" (from ``torch.__config__.show()``).
    blas: str
    #: MKL's reproducibility branch in force ("COMPATIBLE"; "OFF": none), None without MKL.
    mkl_branch: str | None
    #: ATen's CPU capability in force ("AVX2", "AVX512", "DEFAULT", ...).
    cpu_capability: str
    #: torch threads the BNN trains and predicts on.
    model_threads: int
    #: Whether every setting of the mode that applies to this machine is in force.
    in_force: bool
    #: Why not, when not; None otherwise.
    why_not: str | None

    def as_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def _torch_library() -> ctypes.CDLL | None:
    import torch

    folder = Path(torch.__file__).parent / "lib"
    for candidate in sorted(folder.glob("libtorch_cpu.*")):
        with contextlib.suppress(OSError):
            return ctypes.CDLL(str(candidate))  # the copy torch loaded: same soname
    return None


def _mkl_branch() -> str | None:
    """MKL's CNR branch in force, or None if torch has no MKL or does not export the query.
    (Asking fixes the branch for the process: call it only once torch is configured.)"""
    import torch

    if not torch.backends.mkl.is_available():
        return None
    library = _torch_library()
    query = getattr(library, "mkl_serv_cbwr_get", None) if library is not None else None
    if query is None:
        return None
    query.restype, query.argtypes = ctypes.c_int, [ctypes.c_int]
    code = int(query(_MKL_CBWR_BRANCH))
    name = _MKL_BRANCH_NAMES.get(code & ~_MKL_STRICT, f"code {code}")
    return name + (",STRICT" if code & _MKL_STRICT else "")


def _blas() -> str:
    import torch

    shown = torch.__config__.show()
    match = re.search(r"Math Kernel Library Version (\d+\.\d+)", shown)
    if match:
        return f"MKL {match.group(1)}"
    match = re.search(r"BLAS_INFO=(\w+)", shown)
    return match.group(1) if match else "unknown"


_CURRENT: Numerics | None = None


def current() -> Numerics:
    """The mode in force in this process (fixed at torch's first arithmetic, so computed once)."""
    global _CURRENT
    if _CURRENT is None:
        import torch

        mode = _mode()
        branch = _mkl_branch()
        capability = torch.backends.cpu.get_cpu_capability()
        reasons = []
        if error := setting_error():
            reasons.append(error)
        wanted, blas = MKL_BRANCHES[mode], _blas()
        if _is_x86_64():
            if branch is None:
                reasons.append(f"torch's BLAS is {blas}, not MKL, so MKL's {wanted} branch cannot be set")
            elif branch != wanted:
                reasons.append(
                    f"MKL's reproducibility branch is {branch}, not {wanted}: torch ran a matrix "
                    "product before `models` was imported (or MKL_CBWR was changed)"
                )
            if mode == "exact" and capability != ATEN_CAPABILITY.upper():
                reasons.append(
                    f"torch's CPU capability is {capability}, not {ATEN_CAPABILITY.upper()}: torch ran a "
                    "kernel before `models` was imported, or this CPU lacks AVX2 and FMA"
                )
        _CURRENT = Numerics(
            mode=mode,
            architecture=platform.machine(),
            blas=blas,
            mkl_branch=branch,
            cpu_capability=capability,
            model_threads=MODEL_THREADS,
            in_force=not reasons,
            why_not="; ".join(reasons) or None,
        )
    return _CURRENT


_WARNED = False


def warn_if_not_in_force(stacklevel: int = 2) -> None:
    """Warn once per process when the numerical mode asked for is not in force; the
    warning names the caller ``stacklevel`` frames up from the one that calls this."""
    global _WARNED
    state = current()
    if _WARNED or state.in_force:
        return
    _WARNED = True
    warnings.warn(
        f"rover-sim's {state.mode} numerical mode is not in force ({state.why_not}); results may "
        "differ from other runs' in the last digits (lockstep from alone, one machine from another). "
        "Import rover_sim or models before running torch code.",
        RuntimeWarning,
        stacklevel=stacklevel + 1,
    )


@contextlib.contextmanager
def model_threads() -> Iterator[None]:
    """Run the enclosed torch work on the mode's thread count (one), then restore the caller's."""
    threads = current().model_threads
    import torch

    before = torch.get_num_threads()
    if before == threads:
        yield
        return
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def describe_machine() -> dict[str, Any]:
    """Where this process runs: CPU model, vector extensions, torch, BLAS and the mode."""
    import torch

    model = _cpuinfo(("model name", "Model", "CPU part")) or platform.processor() or platform.machine()
    flags = _cpu_flags()
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "vector_extensions": [flag for flag in _VECTOR_FLAGS if flag in flags],
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        **current().as_dict(),
    }
