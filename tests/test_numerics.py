"""The numerical mode: one set of kernels on every x86-64 machine (`models.numerics`).

The exactness promises (lockstep = alone, Ray = local, campaign = single run, the pinned
records) rest on it; these tests hold the mode itself: in force where the project runs
models, thread-independent, reported when it cannot be had, and the same bits on an Intel
and an AMD CPU (under emulation, `scripts/check_numerics.py`).
"""

from __future__ import annotations

import json
import os
import platform
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from models import numerics

ROOT = Path(__file__).resolve().parent.parent
X86_64 = platform.machine().lower() in {"x86_64", "amd64"}


def _python(code: str, **environment: str) -> subprocess.CompletedProcess[str]:
    env = numerics.environment_for("exact")
    env.update(environment, PYTHONPATH=str(ROOT))
    return subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=False)


def test_the_exact_mode_is_in_force_where_the_tests_run_models():
    state = numerics.current()
    assert state.mode == "exact" and state.model_threads == 1
    assert state.in_force, state.why_not
    if X86_64:
        assert state.mkl_branch == "COMPATIBLE" and state.cpu_capability == "AVX2", state


def test_a_bnn_fit_gives_the_same_bits_on_one_thread_or_two():
    import torch

    from models.bnn import BNNModel

    rng = np.random.default_rng(3)
    X = rng.uniform(-3.0, 3.0, (220, 2))
    y = np.sin(X[:, 0]) * np.cos(X[:, 1])
    grid = rng.uniform(-3.0, 3.0, (441, 2))
    before = torch.get_num_threads()
    results = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            network = BNNModel(seed=4, iterations=300, mc_samples=200)
            network.fit(X, y)
            results.append((network._params.clone(), *network.predict(grid)))
            assert torch.get_num_threads() == threads  # the caller's setting is restored
    finally:
        torch.set_num_threads(before)
    (params_1, mean_1, var_1), (params_2, mean_2, var_2) = results
    assert torch.equal(params_1, params_2)
    np.testing.assert_array_equal(mean_1, mean_2)
    np.testing.assert_array_equal(var_1, var_2)


PROBE = """
import json, warnings
import numpy as np
{before}
from models import numerics
from models.bnn import BNNModel
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    network = BNNModel(seed=0, iterations=5, mc_samples=4)
    network.fit(np.zeros((3, 2)), np.zeros(3))
    network.predict(np.zeros((2, 2)))
print(json.dumps({{"state": numerics.current().as_dict(), "warnings": [str(w.message) for w in caught]}}))
"""


def _probe(before: str = "", **environment: str) -> dict:
    done = _python(PROBE.format(before=before), **environment)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.splitlines()[-1])


@pytest.mark.skipif(not X86_64, reason="MKL and ATen's AVX2 kernels are x86-64's")
def test_torch_arithmetic_before_models_leaves_the_mode_unset_and_says_so():
    found = _probe(before="import torch; torch.ones(64, 64) @ torch.ones(64, 64)")
    state = found["state"]
    assert state["mode"] == "exact" and not state["in_force"]
    assert "MKL's reproducibility branch is OFF, not COMPATIBLE" in state["why_not"]
    assert len(found["warnings"]) == 1 and "exact numerical mode is not in force" in found["warnings"][0]
    # Imported first, the same process is in the mode and says nothing.
    found = _probe()
    assert found["state"]["in_force"] and found["warnings"] == []


def test_the_fast_mode_keeps_the_cpus_own_kernels_reproducibly():
    # From this exact-mode process: the child gets none of its library settings.
    assert not set(numerics.LIBRARY_VARIABLES) & set(numerics.environment_for("fast"))
    state = _probe(**{numerics.MODE_VARIABLE: "fast"})["state"]
    assert state["mode"] == "fast" and state["model_threads"] == 1 and state["in_force"]
    if X86_64:
        assert state["mkl_branch"] == "AUTO"


def test_networks_in_lockstep_equal_their_lone_fits_in_the_fast_mode_too():
    """The lockstep test of tests/test_models.py, in a process in the fast mode: MKL's AUTO
    branch keeps it bitwise (without the reproducible mode it fails on AMD CPUs)."""
    env = numerics.environment_for("fast")
    test = "tests/test_models.py::test_bnn_networks_fitted_together_end_bitwise_as_alone"
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-p", "no:cacheprovider", test],
        cwd=ROOT, env=env, capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout[-3000:]
    assert "mode fast (in force)" in done.stdout


def test_a_bad_mode_is_one_clear_line_and_exit_status_2():
    done = _python(
        "import sys; from rover_sim.cli import main; sys.exit(main(['numerics']))",
        **{numerics.MODE_VARIABLE: "fastest"},
    )
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "rover-sim: error: ROVER_SIM_NUMERICS='fastest' is not a numerical mode; use one of: exact, fast "
        "(default exact)"
    )


def test_rover_sim_numerics_says_where_it_runs(capsys):
    from rover_sim.cli import main

    assert main(["numerics", "--json"]) == 0
    described = json.loads(capsys.readouterr().out)
    assert {"cpu", "vector_extensions", "blas", "mkl_branch", "cpu_capability", "in_force"} <= set(described)
    assert described["mode"] == "exact" and described["in_force"] is True


@pytest.mark.slow
@pytest.mark.skipif(not X86_64, reason="emulates x86-64 CPUs")
def test_an_intel_and_an_amd_cpu_give_the_same_bits_in_the_exact_mode(tmp_path):
    """The probe natively and under QEMU with an Intel Haswell's CPUID (MKL's Intel kernels)
    and an AMD EPYC's: in the exact mode every result is the same bits."""
    if shutil.which("qemu-x86_64") is None and shutil.which("qemu-x86_64-static") is None:
        assert not os.environ.get("CI"), "CI installs qemu-user (.ci/run); the cross-CPU check must run there"
        pytest.skip("qemu-x86_64 is not installed (Debian/Ubuntu: apt install qemu-user)")
    report = tmp_path / "numerics.json"
    done = subprocess.run(
        [sys.executable, str(ROOT / "scripts" / "check_numerics.py"), "--iterations", "100", "--json", str(report)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    summary = json.loads(report.read_text())
    assert summary["all_equal"] and set(summary["results"]) == {"native", "Haswell-v4", "EPYC-Rome-v2"}
    for result in summary["results"].values():
        assert result["numerics"]["in_force"] and result["numerics"]["mkl_branch"] == "COMPATIBLE"
