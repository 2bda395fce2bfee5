"""Campaigns: trials from TOML, worker processes, nothing lost and nothing redone."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from rover_sim.errors import UserError
from rover_sim.runs.campaign import load_campaign, run_campaign

CAMPAIGN = """
mode = "grid"
samples = 12
render = false
terrains = ["parabola"]
models = ["gp"]
seeds = [0, 1]

[[strategies]]
name = "snake"

[[strategies]]
name = "{plugin}"
label = "broken"
"""

BROKEN = """
class Broken:
    def reset(self, grid, start, rng):
        pass

    def propose(self, observation):
        raise RuntimeError("this strategy always fails")
"""


TIMING = {"fit_seconds", "predict_seconds", "wall_seconds"}


def assert_same_trials(first: Path, second: Path, names, *, predictions: bool = False) -> None:
    """The named trials of two campaign folders have equal metrics apart from wall-clock
    timings (and, with ``predictions``, bitwise equal prediction.npz arrays)."""
    import numpy as np

    for name in names:
        a = json.loads((first / "trials" / name / "metrics.json").read_text())
        b = json.loads((second / "trials" / name / "metrics.json").read_text())
        # Each worker (a local process, a Ray task) computed in the exact numerical mode.
        for document in (a, b):
            assert document["numerics"]["mode"] == "exact" and document["numerics"]["in_force"], (
                name,
                document["numerics"],
            )
        assert {k: v for k, v in a.items() if k not in TIMING} == {
            k: v for k, v in b.items() if k not in TIMING
        }, name
        if predictions:
            with (
                np.load(first / "trials" / name / "prediction.npz") as x,
                np.load(second / "trials" / name / "prediction.npz") as y,
            ):
                for key in y.files:
                    np.testing.assert_array_equal(x[key], y[key])


@pytest.fixture()
def campaign(tmp_path: Path) -> Path:
    (tmp_path / "broken.py").write_text(BROKEN)
    path = tmp_path / "campaign.toml"
    path.write_text(CAMPAIGN.format(plugin=f"{tmp_path / 'broken.py'}:Broken"))
    return path


def test_a_failing_trial_is_recorded_the_rest_finish_and_a_rerun_redoes_nothing(tmp_path, campaign):
    trials = load_campaign(campaign)
    assert [t.id for t in trials] == [
        "parabola-gp-snake-seed0", "parabola-gp-snake-seed1", "parabola-gp-broken-seed0", "parabola-gp-broken-seed1",
    ]  # fmt: skip
    out = tmp_path / "out"
    # A trial killed mid-way leaves a partial folder; it must be redone, not trusted.
    (out / "trials" / "parabola-gp-snake-seed1.partial").mkdir(parents=True)
    first = run_campaign(trials, out, workers=2, progress=False)
    assert sorted(first["finished"]) == ["parabola-gp-snake-seed0", "parabola-gp-snake-seed1"]
    assert sorted(first["failed"]) == ["parabola-gp-broken-seed0", "parabola-gp-broken-seed1"]
    failure = json.loads((out / "trials" / "parabola-gp-broken-seed0.failed.json").read_text())
    assert "this strategy always fails" in failure["error"]
    assert not list((out / "trials").glob("*.partial"))
    finished = out / "trials" / "parabola-gp-snake-seed0" / "metrics.json"
    stamp = finished.stat().st_mtime_ns
    again = run_campaign(trials, out, workers=2, progress=False)
    assert sorted(again["skipped"]) == sorted(first["finished"]) and not again["finished"]
    assert sorted(again["earlier_failed"]) == sorted(first["failed"])
    assert finished.stat().st_mtime_ns == stamp, "a finished trial was run again"


def test_campaign_results_equal_single_runs(tmp_path, campaign):
    from rover_sim.runs.run import execute

    trial = load_campaign(campaign)[0]
    run_campaign([trial], tmp_path / "out", workers=1, progress=False)
    in_worker = json.loads((tmp_path / "out" / "trials" / trial.id / "metrics.json").read_text())
    in_process = execute(trial.config, None)
    for key in ("samples", "rms", "grid_distance_m", "convergence", "min_location_error_m"):
        assert in_worker[key] == in_process[key], key


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        (
            "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\ncolour = 'red'\n[[strategies]]\nname='snake'",
            "colour",
        ),
        ("terrains = []\nmodels = ['gp']\nseeds = [0]\n[[strategies]]\nname='snake'", "terrains"),
        ("terrains = ['parabola']\nmodels = ['gp']\nseeds = [-1]\n[[strategies]]\nname='snake'", "seeds"),
        (
            "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\nmode = 'fly'\n[[strategies]]\nname='snake'",
            "fly",
        ),
        ("terrains = ['parabola'\n", "not valid TOML"),
        (
            "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\nsamples = 'many'\n[[strategies]]\nname='snake'",
            "samples",
        ),
    ],
)
def test_bad_campaign_files_are_clear_errors(tmp_path, text, fragment):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(UserError, match=fragment):
        load_campaign(path)


def test_a_missing_campaign_file_is_a_clear_error(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        load_campaign(tmp_path / "nothing.toml")


def test_the_shipped_smoke_campaign_loads():
    trials = load_campaign(Path(__file__).resolve().parents[1] / "scripts" / "campaigns" / "smoke.toml")
    assert len(trials) == 16 and all(t.config.mode == "grid" for t in trials)


@pytest.mark.slow
def test_a_campaign_killed_with_sigkill_resumes_to_the_same_results(tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    config = tmp_path / "campaign.toml"
    config.write_text(
        "mode = 'grid'\nsamples = 14\nrender = false\nterrains = ['parabola']\nmodels = ['gp']\n"
        "seeds = [0, 1, 2, 3]\n[[strategies]]\nname = 'snake'\n[[strategies]]\nname = 'active'\n"
    )
    command = [sys.executable, "-m", "rover_sim", "campaign", str(config), "--workers", "2", "--quiet"]
    killed = tmp_path / "killed"
    process = subprocess.Popen([*command, "--out", str(killed)], start_new_session=True)
    trials_dir = killed / "trials"
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and not list(trials_dir.glob("*/metrics.json")):
        time.sleep(0.2)
    os.killpg(process.pid, signal.SIGKILL)  # the campaign and its workers, mid-way
    process.wait()
    before = {p.parent.name: p.stat().st_mtime_ns for p in trials_dir.glob("*/metrics.json")}
    assert 0 < len(before) < 8, "the kill should land mid-way"
    assert subprocess.run([*command, "--out", str(killed)], capture_output=True, timeout=600).returncode == 0
    after = {p.parent.name: p.stat().st_mtime_ns for p in trials_dir.glob("*/metrics.json")}
    assert len(after) == 8 and not list(trials_dir.glob("*.partial"))
    assert all(after[name] == stamp for name, stamp in before.items()), "a finished trial ran twice"
    clean = tmp_path / "clean"
    assert subprocess.run([*command, "--out", str(clean)], capture_output=True, timeout=600).returncode == 0
    assert_same_trials(trials_dir.parent, clean, after)


def _free_port() -> int:
    import socket

    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head():
    """A real single-node Ray cluster on 127.0.0.1, with its own token and temp folder.

    One per module: a Ray client keeps the first token it loads, so every test that
    connects must meet the same head."""
    import os
    import secrets
    import shutil
    import signal
    import socket
    import subprocess
    import sys
    import tempfile
    import time

    import ray  # noqa: F401 - the test extra installs it; fail loudly if it is missing

    home = Path(tempfile.mkdtemp(prefix="rs-ray-", dir="/tmp"))  # Ray's socket paths must stay short
    token = home / "token"
    token.write_text(secrets.token_hex(32))
    previous_token = os.environ.get("RAY_AUTH_TOKEN_PATH")
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(token)
    port = _free_port()
    ray_cli = Path(sys.executable).with_name("ray")
    process = subprocess.Popen(
        [str(ray_cli), "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
         "--num-cpus=2", "--include-dashboard=false", f"--temp-dir={home / 'tmp'}", "--disable-usage-stats"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True, env=dict(os.environ),
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while True:
        assert process.poll() is None, "ray start --head exited"
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            assert time.monotonic() < deadline, "the Ray head did not open its port in 120 s"
            time.sleep(0.5)
    try:
        yield f"127.0.0.1:{port}"
    finally:
        process.send_signal(signal.SIGTERM)
        try:
            process.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
        shutil.rmtree(home, ignore_errors=True)
        if previous_token is None:
            os.environ.pop("RAY_AUTH_TOKEN_PATH", None)
        else:
            os.environ["RAY_AUTH_TOKEN_PATH"] = previous_token


def test_the_ray_backend_on_a_real_local_head_gives_the_local_backends_results(tmp_path, campaign, ray_head):
    trials = load_campaign(campaign)
    on_ray = run_campaign(trials, tmp_path / "ray", backend="ray", ray_address=ray_head, progress=False)
    assert sorted(on_ray["finished"]) == ["parabola-gp-snake-seed0", "parabola-gp-snake-seed1"]
    assert sorted(on_ray["failed"]) == ["parabola-gp-broken-seed0", "parabola-gp-broken-seed1"]
    failure = json.loads((tmp_path / "ray" / "trials" / "parabola-gp-broken-seed1.failed.json").read_text())
    assert "this strategy always fails" in failure["error"]
    local = run_campaign(trials, tmp_path / "local", workers=2, progress=False)
    assert sorted(local["finished"]) == sorted(on_ray["finished"])
    for name in on_ray["finished"]:
        files = sorted(p.name for p in (tmp_path / "ray" / "trials" / name).iterdir())
        assert files == sorted(p.name for p in (tmp_path / "local" / "trials" / name).iterdir())
    assert_same_trials(tmp_path / "ray", tmp_path / "local", on_ray["finished"])
    # A re-run on Ray skips what is done, whichever backend did it.
    again = run_campaign(trials, tmp_path / "local", backend="ray", ray_address=ray_head, progress=False)
    assert sorted(again["skipped"]) == sorted(local["finished"]) and not again["finished"]


def test_an_unreachable_ray_cluster_is_a_clear_error(tmp_path, campaign):
    with pytest.raises(UserError, match="cannot connect to a Ray cluster"):
        run_campaign(load_campaign(campaign), tmp_path / "out", backend="ray",
                     ray_address=f"127.0.0.1:{_free_port()}", progress=False)  # fmt: skip


def test_terrain_tables_give_each_environment_its_noise_and_options(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        "mode = 'grid'\nmodels = ['gp']\nseeds = [0]\nterrains = ['parabola', "
        "{ name = 'parabola', label = 'parabola-noisy', noise_variance = 0.02 }, "
        "{ name = 'lunar-3km', options = { world_scale = 0.1 } }]\n[[strategies]]\nname = 'snake'\n"
    )
    trials = {t.id: t for t in load_campaign(path)}
    assert sorted(trials) == [
        "lunar-3km-gp-snake-seed0",
        "parabola-gp-snake-seed0",
        "parabola-noisy-gp-snake-seed0",
    ]
    assert trials["parabola-noisy-gp-snake-seed0"].config.noise_variance == 0.02
    assert trials["parabola-gp-snake-seed0"].config.noise_variance == 0.0
    assert trials["lunar-3km-gp-snake-seed0"].config.terrain_options == {"world_scale": 0.1}
    assert trials["parabola-noisy-gp-snake-seed0"].environment == "parabola-noisy"


@pytest.mark.parametrize(
    ("terrains", "fragment"),
    [
        ("[{ label = 'x' }]", "needs a name"),
        ("[{ name = 'parabola', colour = 1 }]", "unknown terrain key 'colour'"),
        ("[{ name = 'parabola', noise_variance = 'lots' }]", "'noise_variance' must be a number, got 'lots'"),
        ("['parabola', { name = 'parabola' }]", "share a label"),
        ("[3]", "must be a string or table, got 3"),
    ],
)
def test_bad_terrain_entries_are_clear_errors(tmp_path, terrains, fragment):
    path = tmp_path / "c.toml"
    path.write_text(f"models = ['gp']\nseeds = [0]\nterrains = {terrains}\n[[strategies]]\nname = 'snake'\n")
    with pytest.raises(UserError, match=fragment):
        load_campaign(path)


def test_only_selects_a_subset_and_rejects_bad_filters():
    from rover_sim.runs.campaign import select

    trials = load_campaign(Path(__file__).resolve().parents[1] / "scripts" / "campaigns" / "paper.toml")
    assert len(trials) == 180
    gp = select(trials, ["models=gp"])
    assert len(gp) == 90 and {t.config.model for t in gp} == {"gp"}
    some = select(
        trials, ["models=bnn", "terrains=townsend-noisy,lunar-6km", "strategies=active-nn", "seeds=2"]
    )
    assert sorted(t.id for t in some) == [
        "lunar-6km-bnn-active-nn-seed2",
        "townsend-noisy-bnn-active-nn-seed2",
    ]
    for bad in (["model=gp"], ["models"], ["models="]):
        with pytest.raises(UserError, match="KEY=V1,V2"):
            select(trials, bad)
    with pytest.raises(
        UserError, match=r"terrains='mars' names none of the campaign's terrains; accepted: .*townsend"
    ):
        select(trials, ["terrains=mars"])
    # One misspelt label among good ones is an error too, not a narrower run.
    with pytest.raises(UserError, match=r"strategies='activ-nn' names none.*accepted: .*active-nn"):
        select(trials, ["strategies=active-nn,activ-nn"])
    with pytest.raises(UserError, match=r"seeds='10' names none.*accepted: 0, 1, 2"):
        select(trials, ["seeds=9,10"])


def test_the_shipped_physics_campaign_loads():
    trials = load_campaign(Path(__file__).resolve().parents[1] / "scripts" / "campaigns" / "physics.toml")
    assert len(trials) == 30 and all(t.config.mode == "physics" for t in trials)


def test_campaign_report_writes_the_papers_figures_and_tables(tmp_path):
    import csv

    from rover_sim.cli import main
    from rover_sim.records.campaign_report import write_campaign_report

    path = tmp_path / "c.toml"
    path.write_text(
        "mode = 'grid'\nsamples = 30\nrender = false\nmodels = ['gp', 'bnn']\nseeds = [0, 1]\n"
        "terrains = ['parabola', { name = 'parabola', label = 'parabola-noisy', noise_variance = 0.02 }]\n"
        "[model_options.bnn]\niterations = 20\nmc_samples = 20\n"
        "[[strategies]]\nname = 'snake'\n[[strategies]]\nname = 'active'\nhorizon = 'nn'\n"
    )
    out = tmp_path / "out"
    run_campaign(load_campaign(path), out, workers=2, progress=False)
    assert main(["report", str(out)]) == 0
    report = out / "report"
    names = ["fig08_training_time", "fig09_training_time_per_sample", "fig10_rms_at_convergence",
             "fig11_samples_to_convergence", "fig12_distance_to_convergence", "fig13_min_location_error",
             "fig16_by_strategy"]  # fmt: skip
    for name in names:
        data = (report / f"{name}.png").read_bytes()
        assert data.startswith(b"\x89PNG") and len(data) > 10_000, name
    with open(report / "summary.csv", newline="") as stream:
        summary = list(csv.DictReader(stream))
    assert {(r["environment"], r["model"], r["strategy"]) for r in summary} == {
        (e, m, s)
        for e in ("parabola", "parabola-noisy")
        for m in ("gp", "bnn")
        for s in ("SB snake", "AL-nn")
    }
    row = next(
        r for r in summary if (r["environment"], r["model"], r["strategy"]) == ("parabola", "gp", "AL-nn")
    )
    trials = [
        json.loads(p.read_text()) for p in (out / "trials").glob("parabola-gp-active-nn-seed*/metrics.json")
    ]
    finals = [[e for e in t["rms"] if e is not None][-1] for t in trials]
    assert float(row["final_rms_mean"]) == pytest.approx(sum(finals) / 2, rel=1e-5)
    assert row["trials"] == "2" and row["final_rms_n"] == "2"
    with open(report / "trials.csv", newline="") as stream:
        assert len(list(csv.DictReader(stream))) == 16
    text = (report / "summary.md").read_text()
    assert "| parabola-noisy | BNN | AL-nn |" in text and "fig12_distance_to_convergence.png" in text
    again = write_campaign_report(out, figures=False)
    assert again["trials"] == 16
    # fig16's data: grid trials have no failed legs, so only the final error is drawn.
    by_strategy = again["by_strategy"]
    assert list(by_strategy) == ["parabola", "parabola-noisy"]
    in_seed_order = [
        [e for e in t["rms"] if e is not None][-1] for t in sorted(trials, key=lambda t: t["seed"])
    ]
    assert by_strategy["parabola"][("AL-nn", "gp")] == {"final_rms": in_seed_order}


def test_campaign_report_of_a_folder_without_trials_is_a_clear_error(tmp_path, capsys):
    from rover_sim.cli import main

    assert main(["report", str(tmp_path)]) == 2
    assert "holds no finished trial" in capsys.readouterr().err


def test_a_physics_trial_is_the_same_in_the_main_process_a_worker_and_on_ray(tmp_path, ray_head):
    from rover_sim.runs.run import execute

    path = tmp_path / "physics.toml"
    path.write_text(
        "mode = 'physics'\nsamples = 12\nrender = false\nterrains = ['parabola']\nmodels = ['gp']\n"
        "seeds = [3]\n[[strategies]]\nname = 'active'\nhorizon = 'local'\n"
    )
    trials = load_campaign(path)
    run_campaign(trials, tmp_path / "local", workers=1, progress=False)
    run_campaign(trials, tmp_path / "ray", backend="ray", ray_address=ray_head, progress=False)
    in_process = execute(trials[0].config, None)
    timing = {"fit_seconds", "predict_seconds", "wall_seconds"}

    def stable(document):
        """Everything but wall-clock timings (of the fits, the run and each leg)."""
        document = json.loads(json.dumps(document))
        for sample in document["samples"]:
            sample["leg"].pop("wall_s")
        return {k: v for k, v in document.items() if k not in timing}

    worker = json.loads((tmp_path / "local" / "trials" / trials[0].id / "metrics.json").read_text())
    remote = json.loads((tmp_path / "ray" / "trials" / trials[0].id / "metrics.json").read_text())
    assert stable(worker) == stable(remote) == stable(in_process)
    assert worker["physical_distance_m"][-1] > 0 and len(worker["samples"]) == 12


def test_a_user_strategy_from_a_file_runs_in_a_campaign(tmp_path):
    from tests.test_cli import _readme_plugin

    (tmp_path / "my_strategy.py").write_text(_readme_plugin())
    path = tmp_path / "c.toml"
    path.write_text(
        "mode = 'grid'\nsamples = 14\nrender = false\nterrains = ['parabola']\nmodels = ['gp']\nseeds = [0, 1]\n"
        f"[[strategies]]\nname = '{tmp_path / 'my_strategy.py'}:MostUncertainNeighbour'\nlabel = 'mine'\n"
    )
    trials = load_campaign(path)
    outcome = run_campaign(trials, tmp_path / "out", workers=2, progress=False)
    assert sorted(outcome["finished"]) == ["parabola-gp-mine-seed0", "parabola-gp-mine-seed1"]
    document = json.loads(
        (tmp_path / "out" / "trials" / "parabola-gp-mine-seed0" / "metrics.json").read_text()
    )
    assert (
        document["strategy"].endswith("my_strategy.py:MostUncertainNeighbour")
        and len(document["samples"]) == 14
    )


def test_a_ray_task_whose_worker_dies_is_recorded_as_failed_and_the_rest_finish(tmp_path, ray_head):
    (tmp_path / "crash.py").write_text(
        "import os\n\nclass Crash:\n    def reset(self, grid, start, rng):\n        pass\n\n"
        "    def propose(self, observation):\n        os._exit(3)  # the worker process dies\n"
    )
    path = tmp_path / "c.toml"
    path.write_text(
        "mode = 'grid'\nsamples = 12\nrender = false\nterrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\n"
        f"[[strategies]]\nname = 'snake'\n[[strategies]]\nname = '{tmp_path / 'crash.py'}:Crash'\nlabel = 'crash'\n"
    )
    outcome = run_campaign(
        load_campaign(path), tmp_path / "out", backend="ray", ray_address=ray_head, progress=False
    )
    assert outcome["finished"] == ["parabola-gp-snake-seed0"] and outcome["failed"] == [
        "parabola-gp-crash-seed0"
    ]
    failure = json.loads((tmp_path / "out" / "trials" / "parabola-gp-crash-seed0.failed.json").read_text())
    assert "Ray task was lost" in failure["error"]


BNN_CAMPAIGN = """
mode = "grid"
samples = 13
render = false
terrains = ["parabola"]
models = ["bnn"]
seeds = [0, 1]

[model_options.bnn]
iterations = 80
mc_samples = 10

[[strategies]]
name = "snake"

[[strategies]]
name = "active"
horizon = "nn"

[[strategies]]
name = "{plugin}"
label = "broken"
"""


def test_bnn_trials_in_lockstep_give_exactly_their_lone_results(tmp_path):

    from rover_sim.runs.campaign import lockstep_groups

    (tmp_path / "broken.py").write_text(BROKEN)
    path = tmp_path / "bnn.toml"
    path.write_text(BNN_CAMPAIGN.format(plugin=f"{tmp_path / 'broken.py'}:Broken"))
    trials = load_campaign(path)
    assert [len(group) for group in lockstep_groups(trials, 8)] == [6]
    assert [len(group) for group in lockstep_groups(trials, 4)] == [3, 3]
    assert [len(group) for group in lockstep_groups(trials, 1)] == [1] * 6
    # One torch thread per worker (the default), under which lockstep is bitwise exact.
    workers = os.cpu_count() or 1
    together = run_campaign(trials, tmp_path / "together", workers=workers, progress=False, lockstep=6)
    alone = run_campaign(trials, tmp_path / "alone", workers=workers, progress=False, lockstep=1)
    # The failing trials (they fail before any fit) leave the others to go on without them.
    assert sorted(together["failed"]) == sorted(alone["failed"]) == ["parabola-bnn-broken-seed0",
                                                                     "parabola-bnn-broken-seed1"]  # fmt: skip
    assert sorted(together["finished"]) == sorted(alone["finished"]) and len(together["finished"]) == 4
    assert_same_trials(tmp_path / "together", tmp_path / "alone", together["finished"], predictions=True)
    for name in together["finished"]:
        fits = json.loads((tmp_path / "together" / "trials" / name / "metrics.json").read_text())[
            "fit_seconds"
        ]
        assert all(s is None or s > 0 for s in fits)
    with pytest.raises(UserError, match="lockstep must be an integer >= 1"):
        run_campaign(trials, tmp_path / "bad", progress=False, lockstep=0)


def test_bnn_lockstep_groups_on_ray_give_the_local_results(tmp_path, ray_head):
    (tmp_path / "broken.py").write_text(BROKEN)
    path = tmp_path / "bnn.toml"
    path.write_text(BNN_CAMPAIGN.format(plugin=f"{tmp_path / 'broken.py'}:Broken"))
    trials = load_campaign(path)
    on_ray = run_campaign(
        trials, tmp_path / "ray", backend="ray", ray_address=ray_head, progress=False, lockstep=3
    )
    local = run_campaign(trials, tmp_path / "local", workers=os.cpu_count() or 1, progress=False, lockstep=1)
    assert sorted(on_ray["finished"]) == sorted(local["finished"]) and len(local["finished"]) == 4
    assert sorted(on_ray["failed"]) == sorted(local["failed"]) and len(local["failed"]) == 2
    assert_same_trials(tmp_path / "ray", tmp_path / "local", local["finished"], predictions=True)


def test_every_number_in_a_campaign_table_names_its_unit():
    from rover_sim.records.tables import markdown_table

    row = {
        "terrain": "parabola", "model": "gp", "strategy": "snake", "trials": 1, "converged": 1,
        "ended_by_budget": 0,
        **{key: [1.0] for key in (
            "fit_s", "final_rms", "rms_c", "i_c", "d_c_units", "e_min_units", "distance_units", "physical_units",
            "physical_d_c_units", "reached", "energy_j", "driving_slip_percent", "skid_percent", "sinkage_mm",
            "failed_legs",
            "battery_kj", "mission_h", "rms_energy_auc", "failed_per_km", "conv_energy_kj",
        )},
    }  # fmt: skip
    header = markdown_table([row]).splitlines()[0].strip("|").split("|")
    names = [name.strip() for name in header]
    assert len(names) == 25
    labels = {"terrain", "model", "strategy"}
    assert all(name in labels or name.endswith(")") and "(" in name for name in names), names
    # The error over the budget takes the older area's place, and the rough/smooth split joins.
    row.update({key: [0.5] for key in ("rms_budget_mean", "rms_at_25_percent", "rms_at_50_percent",
                                       "rms_at_75_percent", "rms_at_100_percent", "rough_rms", "smooth_rms")})  # fmt: skip
    names = [name.strip() for name in markdown_table([row]).splitlines()[0].strip("|").split("|")]
    assert len(names) == 28 and "RMS·J area (field units × J)" not in names
    assert "mean RMS over the budget (field units)" in names
    assert all(name in labels or name.endswith(")") and "(" in name for name in names), names
