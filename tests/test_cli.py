"""The command line: listing, runs, the demo, user plugins and bad input."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def rover_sim(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "rover_sim", *args],
        capture_output=True,
        text=True,
        cwd=cwd or ROOT,
        timeout=600,
    )


def assert_user_error(result: subprocess.CompletedProcess, *fragments: str) -> None:
    """Exit status 2 (the documented status of bad input), one line on stderr naming the
    problem, no traceback."""
    assert result.returncode == 2, (result.returncode, result.stdout, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert lines, "no error message"
    message = lines[-1]
    for fragment in fragments:
        assert fragment in message, message


def test_list_names_every_registered_thing():
    from rover_sim.registry import KINDS

    result = rover_sim("list")
    assert result.returncode == 0
    for heading in ("terrains:", "models:", "strategies:", "rovers:"):
        assert re.search(rf"^{heading}$", result.stdout, re.M), heading
    for registry in KINDS.values():
        for name, plugin in registry.plugins().items():
            assert re.search(
                rf"^\s+{re.escape(name)}\s+{re.escape(plugin.description)}$", result.stdout, re.M
            ), name


def test_run_writes_metrics(tmp_path):
    out = tmp_path / "run"
    result = rover_sim(
        "run", "--terrain", "parabola", "--model", "gp", "--strategy", "spiral",
        "--samples", "15", "--seed", "2", "--noise", "0.02", "--out", str(out), "--quiet", "--no-render",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    document = json.loads((out / "metrics.json").read_text())
    assert document["strategy"] == "spiral" and document["noise_variance"] == 0.02
    assert len(document["samples"]) == 15
    assert "grid distance" in result.stdout and "physical distance" in result.stdout
    # Each energy figure says what it is: the motors' work, and what the battery paid for everything.
    assert "motors' mechanical work" in result.stdout and "battery drawn:" in result.stdout
    assert document["mode"] == "physics" and len(document["physical_distance_m"]) == 15
    assert document["timestep_s"] == 0.005


def test_a_run_of_only_seed_samples_says_the_strategy_never_sees_a_model(tmp_path):
    result = rover_sim(
        "run", "--mode", "grid", "--terrain", "parabola", "--samples", "10", "--out", str(tmp_path / "r"), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "warning: --samples 10 takes no more than the 10 seed samples" in result.stderr
    quiet = rover_sim(
        "run", "--mode", "grid", "--terrain", "parabola", "--samples", "11", "--out", str(tmp_path / "s"), "--quiet",
    )  # fmt: skip
    assert quiet.returncode == 0 and "warning" not in quiet.stderr


def test_grid_mode_still_replicates_the_paper(tmp_path):
    out = tmp_path / "run"
    result = rover_sim("run", "--mode", "grid", "--samples", "12", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    document = json.loads((out / "metrics.json").read_text())
    assert document["mode"] == "grid" and "physical_distance_m" not in document
    assert "physical distance" not in result.stdout


@pytest.mark.slow
def test_demo_runs_and_summarises(tmp_path):
    result = rover_sim("demo", "--out", str(tmp_path / "demo"), "--quiet")
    assert result.returncode == 0, result.stderr
    assert "final RMS error" in result.stdout
    assert "grid distance" in result.stdout and "physical distance" in result.stdout
    document = json.loads((tmp_path / "demo" / "metrics.json").read_text())
    assert document["mode"] == "physics" and len(document["samples"]) == 60
    written = {p.name for p in (tmp_path / "demo").iterdir()}
    assert {"run.mcap", "metrics.json", "maps.png", "curves.png", "trajectory.png"} <= written
    from tests.test_readme import readme_run_folder_files

    assert written <= readme_run_folder_files(), "the README's run-folder table misses a file the demo wrote"
    from rover_sim.records.render import gl_backend_available

    if gl_backend_available()[0]:
        assert "video.mp4" in written and "video" in result.stdout


def _readme_plugin() -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(r"```python\n(# my_strategy\.py.*?)```", text, re.S)
    assert match, "README has no example plugin block starting with '# my_strategy.py'"
    return match.group(1)


def test_the_readme_example_plugin_runs_from_a_file(tmp_path):
    code = _readme_plugin()
    assert len(code.strip().splitlines()) <= 25
    (tmp_path / "my_strategy.py").write_text(code)
    out = tmp_path / "run"
    result = rover_sim(
        "run", "--strategy", f"{tmp_path / 'my_strategy.py'}:MostUncertainNeighbour",
        "--samples", "20", "--out", str(out), "--quiet", "--no-render",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    document = json.loads((out / "metrics.json").read_text())
    cells = [s["cell"] for s in document["samples"]]
    assert len(set(cells)) == 20
    assert document["rejected_waypoints"] == 0


def test_a_plugin_given_as_module_and_class(tmp_path):
    (tmp_path / "plugin_pkg").mkdir()
    (tmp_path / "plugin_pkg" / "__init__.py").write_text("")
    (tmp_path / "plugin_pkg" / "walk.py").write_text(_readme_plugin())
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "rover_sim", "run", "--strategy", "plugin_pkg.walk:MostUncertainNeighbour",
         "--samples", "12", "--out", str(out), "--quiet", "--no-render"],
        capture_output=True, text=True, cwd=tmp_path, timeout=600,
        env={**__import__("os").environ, "PYTHONPATH": str(tmp_path)},
    )  # fmt: skip
    assert result.returncode == 0, result.stderr


BAD_INPUT = [
    (["--terrain", "mars"], ["unknown terrain 'mars'", "parabola"]),
    (["--model", "svm"], ["unknown model 'svm'", "gp"]),
    (["--strategy", "zigzag"], ["unknown strategy 'zigzag'", "snake"]),
    (["--strategy", "snak"], ["unknown strategy 'snak'", "did you mean 'snake'?"]),
    (["--terrain-option", "grid_sise=5"], ["no option 'grid_sise'", "did you mean 'grid_size'?"]),
    (["--strategy", "nowhere.py:Walk"], ["does not exist"]),
    (["--samples", "-5"], ["--samples", "-5"]),
    (["--samples", "5"], ["at least the 10 seed samples"]),
    (["--samples", "500"], ["500", "441"]),
    (["--noise", "-1"], ["--noise", "got -1", ">= 0"]),
    (["--noise", "nan"], ["--noise", "finite", "nan"]),
    (["--mode", "teleport"], ["unknown mode 'teleport'", "physics, grid"]),
    (["--speed-limit", "-1"], ["--speed-limit", "got -1", "> 0 m/s"]),
    (["--frame-rate", "0"], ["--frame-rate", "got 0", "> 0 Hz"]),
    (["--world-scale", "3"], ["--world-scale", "got 3", "(0, 1]"]),
    (["--mode", "grid", "--gravity", "3.7"], ["--gravity", "physics only"]),
    (["--timestep", "0.05"], ["timestep", "0.05", "0.01"]),
    (["--timestep", "0"], ["timestep", "got 0"]),
    (["--mode", "grid", "--timestep", "0.002"], ["--timestep", "physics only"]),
    (["--strategy", "snake", "--horizon", "nn"], ["no option 'horizon'"]),
    (["--terrain-option", "grid_size=2"], ["grid_size", "at least 3"]),
    (["--terrain-option", "colour=red"], ["no option 'colour'", "grid_size"]),
    (["--model-option", "iterations=0"], ["iterations", "0"]),
    (["--dem", "missing.tif"], ["missing.tif"]),
    (["--dem-scale", "0.5"], ["--dem-scale", "needs --dem"]),
]


@pytest.mark.parametrize(("arguments", "fragments"), BAD_INPUT, ids=[" ".join(a) for a, _ in BAD_INPUT])
def test_bad_input_is_one_clear_line(tmp_path, arguments, fragments):
    out = tmp_path / "run"
    result = rover_sim("run", *arguments, "--out", str(out), "--quiet")
    assert_user_error(result, *fragments)
    assert not (out / "metrics.json").exists()


def test_plugin_file_without_the_class_or_raising_on_import(tmp_path):
    (tmp_path / "empty.py").write_text("class Other:\n    pass\n")
    (tmp_path / "broken.py").write_text("raise RuntimeError('boom')\n")
    assert_user_error(
        rover_sim("run", "--strategy", f"{tmp_path / 'empty.py'}:Walk", "--out", str(tmp_path / "a")),
        "defines no 'Walk'",
        "Other",
    )
    (tmp_path / "walker.py").write_text("class Walker:\n    pass\n")
    assert_user_error(
        rover_sim("run", "--strategy", f"{tmp_path / 'walker.py'}:Walk", "--out", str(tmp_path / "c")),
        "defines no 'Walk'",
        "did you mean 'Walker'?",
    )
    assert_user_error(
        rover_sim("run", "--strategy", f"{tmp_path / 'broken.py'}:Walk", "--out", str(tmp_path / "b")),
        "RuntimeError on import: boom",
    )


def test_corrupt_and_all_nodata_geotiffs_are_clear_errors(tmp_path):
    corrupt = tmp_path / "corrupt.tif"
    corrupt.write_bytes(b"II*\x00" + b"\x07" * 64)
    assert_user_error(rover_sim("run", "--dem", str(corrupt), "--out", str(tmp_path / "a")), "corrupt.tif")
    import numpy as np

    from terrains.base import Raster
    from terrains.geotiff import write_geotiff

    empty = tmp_path / "empty.tif"
    write_geotiff(empty, Raster(np.full((20, 20), np.nan), 0.0, 0.0, 250.0, 250.0), nodata=-9999.0)
    assert_user_error(rover_sim("run", "--dem", str(empty), "--out", str(tmp_path / "b")), "nodata")


def test_geotiff_terrain_runs_and_rasters_that_do_not_overlap_are_an_error(tmp_path):
    import numpy as np

    from terrains.base import Raster
    from terrains.geotiff import write_geotiff
    from terrains.lunar import write_crater_geotiffs

    dem, science = write_crater_geotiffs(tmp_path, swath_m=3000.0, seed=0)
    out = tmp_path / "run"
    result = rover_sim(
        "run", "--dem", str(dem), "--science", str(science), "--dem-scale", "0.5", "--dem-nodata", "32767",
        "--science-nodata", "-9999", "--samples", "12", "--mode", "grid", "--out", str(out), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    document = json.loads((out / "metrics.json").read_text())
    assert document["grid_spacing_m"] == 250.0

    far = tmp_path / "far.tif"
    write_geotiff(far, Raster(np.ones((10, 10)), 1e7, 1e7, 250.0, 250.0))
    assert_user_error(
        rover_sim(
            "run",
            "--dem",
            str(dem),
            "--science",
            str(far),
            "--dem-scale",
            "0.5",
            "--out",
            str(tmp_path / "x"),
        ),
        "overlap",
    )


def test_terrain_export_writes_geotiffs_that_read_back_as_the_same_terrain(tmp_path):
    from terrains.lunar import lunar_3km

    result = rover_sim("terrain", "export", "lunar-3km", "--out", str(tmp_path))
    assert result.returncode == 0, result.stderr
    *_, warning, printed = result.stdout.strip().splitlines()
    command = printed.split("read them back: ", 1)[1]
    # The printed read-back is the seconds-long grid run, and says what physics would cost.
    assert command.startswith("rover-sim run --mode grid ")
    assert "most of an hour" in warning
    arguments = command.split()[1:-2] + [
        "--samples",
        "10",
        "--mode",
        "grid",
        "--out",
        str(tmp_path / "run"),
        "--quiet",
    ]
    run = rover_sim(*arguments)
    assert run.returncode == 0, run.stderr
    document = json.loads((tmp_path / "run" / "metrics.json").read_text())
    terrain = lunar_3km()
    assert document["grid_cells"] == terrain.num_cells
    assert document["true_min_xy"] == terrain.true_min_xy_m.tolist()
    again = rover_sim("terrain", "export", "lunar-3km", "--out", str(tmp_path))
    assert_user_error(again, "exists", "--overwrite")


def test_report_rebuilds_a_run_and_reads_a_cut_off_log(tmp_path):
    out = tmp_path / "run"
    result = rover_sim("run", "--mode", "grid", "--samples", "14", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    assert {"run.mcap", "metrics.json", "maps.png", "curves.png", "trajectory.png"} <= {
        p.name for p in out.iterdir()
    }
    report = rover_sim("report", str(out))
    assert report.returncode == 0, report.stderr
    assert "complete: 14 of 14 samples" in report.stdout
    original = json.loads((out / "metrics.json").read_text())
    rebuilt = json.loads((out / "report" / "metrics.json").read_text())
    for key in ("rms", "grid_distance_m", "convergence", "min_location_error_m"):
        assert rebuilt[key] == original[key], key
    # Cut the log in half, as a killed run would leave it.
    cut = tmp_path / "cut"
    cut.mkdir()
    data = (out / "run.mcap").read_bytes()
    (cut / "run.mcap").write_bytes(data[: len(data) // 2])
    partial = rover_sim("report", str(cut))
    assert partial.returncode == 0, partial.stderr
    assert "incomplete: the log ends after sample" in partial.stdout
    assert (cut / "report" / "curves.png").stat().st_size > 0
    assert_user_error(rover_sim("report", str(tmp_path / "nothing")), "no run.mcap")


def test_no_render_writes_no_pictures(tmp_path):
    out = tmp_path / "run"
    result = rover_sim("run", "--samples", "11", "--no-render", "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr
    names = {p.name for p in out.iterdir()}
    assert {"run.mcap", "metrics.json"} <= names
    assert not names & {"video.mp4", "maps.png", "curves.png", "trajectory.png"}


def test_terrain_export_as_a_mesh(tmp_path):
    import trimesh

    path = tmp_path / "parabola.ply"
    result = rover_sim("terrain", "export", "parabola", "--format", "ply", "--out", str(path))
    assert result.returncode == 0, result.stderr
    mesh = trimesh.load(path, force="mesh")
    assert mesh.vertices.shape[0] > 1000
    assert_user_error(
        rover_sim("terrain", "export", "parabola", "--format", "obj", "--out", str(path)), "obj", "glb"
    )


def test_compare_gives_every_strategy_the_same_start_and_noise_and_runs_a_user_plugin(tmp_path):
    (tmp_path / "my_strategy.py").write_text(_readme_plugin())
    out = tmp_path / "cmp"
    plugin = f"{tmp_path / 'my_strategy.py'}:MostUncertainNeighbour"
    result = rover_sim(
        "compare", "--terrain", "parabola", "--strategies", f"snake,active,{plugin}", "--seeds", "0,1",
        "--samples", "12", "--mode", "grid", "--noise", "0.02", "--out", str(out), "--quiet",
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert "MostUncertainNeighbour" in result.stdout and "SB snake" in result.stdout
    documents = [json.loads(p.read_text()) for p in sorted(out.glob("trials/*/metrics.json"))]
    assert len(documents) == 6
    for seed in (0, 1):
        runs = [d for d in documents if d["seed"] == seed]
        assert len({tuple(d["start_xy"]) for d in runs}) == 1, "every strategy starts in the same cell"
        noise = [[s["value"] - s["truth"] for s in d["samples"]] for d in runs]
        for other in noise[1:]:
            assert other == pytest.approx(noise[0], abs=1e-12), "every strategy sees the same noise draws"
    assert (out / "comparison.md").read_text().count("| parabola noisy |") == 3
    assert (out / "comparison.png").stat().st_size > 10_000


def test_campaign_lockstep_below_one_is_a_user_error(tmp_path):
    result = rover_sim(
        "campaign", "scripts/campaigns/smoke.toml", "--out", str(tmp_path / "c"), "--lockstep", "0", "--quiet"
    )
    assert_user_error(result, "--lockstep must be >= 1", "got 0")
    assert not (tmp_path / "c").exists(), "a refused campaign wrote its folder"


def test_campaign_lockstep_default_is_the_campaign_modules():
    from rover_sim.cli import _parser
    from rover_sim.runs.campaign import DEFAULT_LOCKSTEP

    arguments = _parser().parse_args(["campaign", "c.toml", "--out", "o"])
    assert arguments.lockstep == DEFAULT_LOCKSTEP


def test_a_random_field_is_a_terrain_a_run_takes_with_its_options(tmp_path):
    result = rover_sim(
        "run", "--terrain", "random-field", "--terrain-option", "field_seed=7", "--terrain-option", "split=test",
        "--mode", "grid", "--samples", "14", "--no-render", "--quiet", "--out", str(tmp_path / "run"),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    metrics = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert metrics["terrain"] == "random-field(field_seed=7, split=test)"
    assert_user_error(
        rover_sim(
            "run",
            "--terrain",
            "random-field",
            "--terrain-option",
            "split=val",
            "--out",
            str(tmp_path / "bad"),
        ),
        "unknown split 'val'; expected one of train, test",
    )
    assert not (tmp_path / "bad").exists()
