"""Process and storage faults: Ctrl-C, SIGTERM and SIGKILL during runs and campaigns, a full
or read-only output folder, and run folders that must not be overwritten silently."""

from __future__ import annotations

import errno
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from rover_sim.cli import main

RUN = [sys.executable, "-m", "rover_sim", "run", "--terrain", "parabola", "--samples", "60", "--no-render"]
CAMPAIGN = (
    "mode = 'grid'\nsamples = 30\nrender = false\nterrains = ['parabola']\nmodels = ['gp']\n"
    "seeds = [0, 1, 2, 3, 4, 5]\n[[strategies]]\nname = 'snake'\n"
)


def _interruptible() -> None:
    """Child set-up: a background shell starts jobs with SIGINT ignored, and Python then
    installs no Ctrl-C handler; restore the default so that the test sees what a terminal
    user sees."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _wait_for(predicate, timeout: float = 240.0) -> None:
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out waiting"
        time.sleep(0.1)


def _group_gone(pgid: int, timeout: float = 30.0) -> bool:
    """Whether every process of the group has exited (within ``timeout``)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.2)
    return False


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_a_run_stopped_by_ctrl_c_sigterm_or_sigkill_keeps_its_log(tmp_path, signum):
    out = tmp_path / "run"
    process = subprocess.Popen(
        [*RUN, "--quiet", "--out", str(out)], stderr=subprocess.PIPE, text=True, preexec_fn=_interruptible
    )
    _wait_for(lambda: (out / "run.mcap").exists() and (out / "run.mcap").stat().st_size > 200_000)
    process.send_signal(signum)
    _, stderr = process.communicate(timeout=120)
    if signum == signal.SIGKILL:
        assert process.returncode == -signal.SIGKILL
    else:
        assert process.returncode == 130, stderr
        assert "Traceback" not in stderr and "run interrupted" in stderr and str(out / "run.mcap") in stderr
    assert not (out / "metrics.json").exists()
    assert not list(out.glob(".*.tmp")) or signum == signal.SIGKILL  # a clean stop leaves no temporary file
    # The log so far is readable, and the folder is not silently reused.
    assert main(["report", str(out)]) == 0
    again = subprocess.run([*RUN, "--quiet", "--out", str(out)], capture_output=True, text=True, timeout=300)
    assert again.returncode == 2 and "unfinished run" in again.stderr and "--overwrite" in again.stderr


def test_overwrite_leaves_nothing_of_the_earlier_run(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["run", "--mode", "grid", "--samples", "12", "--quiet", "--out", str(out)]) == 0
    assert (out / "maps.png").exists()
    assert (
        main(["run", "--mode", "grid", "--samples", "12", "--quiet", "--no-render", "--out", str(out)]) == 2
    )
    assert "already holds a run" in capsys.readouterr().err
    assert main(["run", "--mode", "grid", "--samples", "12", "--quiet", "--no-render", "--overwrite",
                 "--out", str(out)]) == 0  # fmt: skip
    assert not (out / "maps.png").exists(), "a figure of the earlier run survived --overwrite"
    assert json.loads((out / "metrics.json").read_text())["samples"]


def test_a_full_disk_is_one_clear_line_and_earlier_files_survive(tmp_path, monkeypatch, capsys):
    import rover_sim.runs.run as run

    def full(path, **arrays):
        raise OSError(errno.ENOSPC, "No space left on device", str(path))

    monkeypatch.setattr(run, "write_npz_atomic", full)
    out = tmp_path / "run"
    assert (
        main(["run", "--mode", "grid", "--samples", "12", "--quiet", "--no-render", "--out", str(out)]) == 1
    )
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "No space left on device" in err and "prediction.npz" in err
    assert "Traceback" not in err


def _mount_tmpfs(where: Path, options: str) -> bool:
    where.mkdir()
    result = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)], capture_output=True)
    return result.returncode == 0


@pytest.mark.parametrize(("options", "fragment", "status"), [
    ("size=256k", "No space left on device", 1),
    ("size=4m,ro", "Read-only file system", 2),
])  # fmt: skip
def test_a_real_full_or_read_only_file_system(tmp_path, options, fragment, status):
    """On a real small or read-only tmpfs (where this machine lets the tests mount one)."""
    where = Path(f"/tmp/rover-sim-fs-{os.getpid()}-{status}")
    if not _mount_tmpfs(where, options):
        where.rmdir()
        pytest.skip("mounting a tmpfs needs privileges this machine does not give the tests")
    try:
        result = subprocess.run([*RUN[:-3], "--mode", "grid", "--samples", "60", "--no-render", "--quiet",
                                 "--out", str(where / "run")], capture_output=True, text=True, timeout=300)  # fmt: skip
        assert result.returncode == status, result.stderr
        assert fragment in result.stderr and "Traceback" not in result.stderr
        assert result.stderr.count("\n") == 1
    finally:
        subprocess.run(["umount", str(where)], check=False)
        where.rmdir()


def _campaign(tmp_path: Path) -> tuple[list[str], Path]:
    config = tmp_path / "campaign.toml"
    config.write_text(CAMPAIGN)
    out = tmp_path / "out"
    return [sys.executable, "-m", "rover_sim", "campaign", str(config), "--workers", "2", "--quiet",
            "--out", str(out)], out  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("how", ["ctrl-c", "sigterm", "sigkill"])
def test_a_stopped_campaign_leaves_no_worker_behind_and_resumes(tmp_path, how):
    command, out = _campaign(tmp_path)
    process = subprocess.Popen(
        command, stderr=subprocess.PIPE, text=True, start_new_session=True, preexec_fn=_interruptible
    )
    _wait_for(lambda: bool(list((out / "trials").glob("*/metrics.json"))))
    if how == "ctrl-c":
        os.killpg(process.pid, signal.SIGINT)  # the terminal sends it to the whole group
    elif how == "sigterm":
        process.send_signal(signal.SIGTERM)  # the campaign process alone
    else:
        process.send_signal(signal.SIGKILL)
    _, stderr = process.communicate(timeout=120)
    if how != "sigkill":
        assert process.returncode == 130, stderr
        assert "campaign interrupted" in stderr and "resume" in stderr and "Traceback" not in stderr
    assert _group_gone(process.pid), "a worker outlived the campaign process"
    finished = {p.parent.name: p.stat().st_mtime_ns for p in (out / "trials").glob("*/metrics.json")}
    time.sleep(1.0)
    assert finished == {p.parent.name: p.stat().st_mtime_ns for p in (out / "trials").glob("*/metrics.json")}
    again = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr
    after = {p.parent.name: p.stat().st_mtime_ns for p in (out / "trials").glob("*/metrics.json")}
    assert len(after) == 6 and not list((out / "trials").glob("*.partial"))
    assert all(after[name] == stamp for name, stamp in finished.items()), "a finished trial ran again"
