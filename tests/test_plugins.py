"""Plugins: one registry shape, the contract checks, and the README's plugin files run as
a new user would run them."""

from __future__ import annotations

import json
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from rover_sim.cli import main
from rover_sim.errors import UserError
from rover_sim.registry import KINDS, Registry, make_strategy, register, registry
from rover_sim.testing import CHECKS, assert_plugin, check_plugin

ROOT = Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()

#: Options that keep a contract check fast (the BNN's defaults take seconds per fit).
FAST = {("model", "bnn"): {"iterations": 100, "mc_samples": 20}}


def _readme_files() -> dict[str, str]:
    """The README's plugin files: each ```python block that starts with ``# NAME.py``."""
    return {name: code for code, name in re.findall(r"```python\n(# (\w+\.py)\n.*?)```", README, re.S)}


@pytest.mark.parametrize(
    ("kind", "name"), [(kind, name) for kind, r in KINDS.items() for name in r.names()], ids=lambda v: v
)
def test_every_registered_plugin_passes_its_contract(kind, name):
    assert check_plugin(kind, name, FAST.get((kind, name))) == []


def test_every_kind_has_a_check_and_an_entry_point_group():
    assert set(CHECKS) == set(KINDS)
    assert [r.group for r in KINDS.values()] == [
        "rover_sim.terrains", "rover_sim.models", "rover_sim.strategies", "rover_sim.rovers", "rover_sim.soils"
    ]  # fmt: skip


@pytest.fixture
def readme_plugins(tmp_path, monkeypatch):
    """The README's plugin files, written into a folder outside the repository."""
    files = _readme_files()
    assert set(files) == {"my_strategy.py", "my_model.py", "my_terrain.py", "my_rover.py", "my_soil.py"}
    for name, code in files.items():
        (tmp_path / name).write_text(code)
    monkeypatch.chdir(tmp_path)
    return tmp_path


@pytest.mark.parametrize(
    ("kind", "spec"),
    [
        ("strategy", "my_strategy.py:MostUncertainNeighbour"),
        ("model", "my_model.py:InverseDistance"),
        ("terrain", "my_terrain.py:ridge"),
        ("rover", "my_rover.py:HEAVY_SOJOURNER"),
        ("soil", "my_soil.py:LOOSE_REGOLITH"),
    ],
)
def test_the_readmes_plugins_pass_the_checker_command(readme_plugins, capsys, kind, spec):
    assert f"rover-sim check {kind} {spec}" in README
    assert main(["check", kind, spec]) == 0
    assert capsys.readouterr().out.startswith(f"ok: {kind} {spec!r}")


def test_a_model_with_only_fit_and_predict_runs(readme_plugins):
    # The README's model has no seed, no name and no options(): the contract asks for none.
    assert main(["run", "--mode", "grid", "--model", "my_model.py:InverseDistance", "--model-option", "power=3",
                 "--samples", "14", "--no-render", "--quiet", "--out", "idw"]) == 0  # fmt: skip
    document = json.loads((readme_plugins / "idw" / "metrics.json").read_text())
    assert document["model_options"] == {} and document["rms"][-1] is not None


def test_a_strategy_and_a_terrain_from_files_drive_in_physics(readme_plugins):
    assert main(["run", "--terrain", "my_terrain.py:ridge", "--terrain-option", "height_m=1.0",
                 "--strategy", "my_strategy.py:MostUncertainNeighbour", "--samples", "12", "--no-render",
                 "--quiet", "--out", "ridge"]) == 0  # fmt: skip
    document = json.loads((readme_plugins / "ridge" / "metrics.json").read_text())
    assert document["terrain"] == "ridge" and document["physical_distance_m"][-1] > 10
    assert len({sample["cell"] for sample in document["samples"]}) == 12


def test_a_soil_from_a_file_drives_and_benches(readme_plugins):
    assert main(["run", "--soil", "my_soil.py:LOOSE_REGOLITH", "--samples", "11", "--no-render", "--quiet",
                 "--out", "loose"]) == 0  # fmt: skip
    document = json.loads((readme_plugins / "loose" / "metrics.json").read_text())
    assert document["soil"] == "my_soil.py:LOOSE_REGOLITH" and document["sinkage_mean_m"] > 0
    line = next(
        line
        for line in README.splitlines()
        if line.startswith("python scripts/bench_slip.py --rover sojourner")
    )
    words = line.split("#", 1)[0].split()[2:] + ["--smoke", "--json", "slip.json"]  # the time comment dropped
    done = subprocess.run([sys.executable, str(ROOT / "scripts" / "bench_slip.py"), *words], cwd=readme_plugins,
                          capture_output=True, text=True, timeout=300)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads((readme_plugins / "slip.json").read_text())["soil"] == "my_soil.py:LOOSE_REGOLITH"


def test_a_broken_soil_is_caught(tmp_path):
    (tmp_path / "bad_soil.py").write_text(
        textwrap.dedent(
            """
            import dataclasses
            from rover_sim.sim.soil import LUNAR_REGOLITH, Soil, bekker_equivalent

            NOT_A_SOIL = {"friction_angle_deg": 30}

            class Slick(Soil):  # a soil that never grips
                def shear_limit(self, load_n, area_m2):
                    return 0.0

            BEKKER = bekker_equivalent(LUNAR_REGOLITH, width_m=0.07, gravity_m_s2=1.62)
            FRICTIONLESS = Slick(**dataclasses.asdict(BEKKER))
            """
        )
    )
    with pytest.raises(UserError, match="not a rover_sim.sim.soil.Soil"):
        check_plugin("soil", f"{tmp_path / 'bad_soil.py'}:NOT_A_SOIL")
    problems = check_plugin("soil", f"{tmp_path / 'bad_soil.py'}:FRICTIONLESS")
    assert any("thrust must rise with slip" in p for p in problems), problems


def test_the_checker_reports_each_broken_contract(tmp_path, capsys):
    (tmp_path / "broken.py").write_text(
        textwrap.dedent(
            """
            import numpy as np

            class Stubborn:
                def reset(self, grid, start, rng):
                    self.grid = grid
                def propose(self, obs):
                    return tuple(self.grid.xy_m[0])  # the same cell every time

            class Restless:
                def reset(self, grid, start, rng):
                    self.grid = grid
                def propose(self, obs):
                    return tuple(self.grid.xy_m[np.random.randint(len(self.grid.xy_m))])  # global randomness

            class Overconfident:
                def fit(self, X, y):
                    self.mean = float(np.mean(y))
                def predict(self, X):
                    return np.full(len(X), self.mean), -np.ones(len(X))

            class Shapeless:
                def fit(self, X, y):
                    pass
                def predict(self, X):
                    return [0.0], [1.0]
            """
        )
    )
    cases = {
        ("strategy", "Stubborn"): "proposed an already sampled cell 19 times",
        ("strategy", "Restless"): "same seed gave another path",
        ("model", "Overconfident"): "variance must be >= 0",
        ("model", "Shapeless"): "must have shape (49,)",
    }
    for (kind, name), fragment in cases.items():
        problems = check_plugin(kind, f"{tmp_path / 'broken.py'}:{name}")
        assert any(fragment in p for p in problems), (name, problems)
        assert main(["check", kind, f"{tmp_path / 'broken.py'}:{name}"]) == 1
        assert fragment in capsys.readouterr().out
    with pytest.raises(AssertionError, match="breaks the contract"):
        assert_plugin("model", f"{tmp_path / 'broken.py'}:Overconfident")


def test_the_terrain_check_refuses_a_grid_at_the_edge_of_its_data(tmp_path):
    (tmp_path / "edge.py").write_text(
        textwrap.dedent(
            """
            import numpy as np
            from terrains import Raster, terrain_from_rasters

            def edge():
                x = np.arange(-10.0, 10.5, 0.5)
                flat = Raster(np.zeros((len(x), len(x))), x0_m=-10.0, y0_m=-10.0, dx_m=0.5, dy_m=0.5)
                return terrain_from_rasters("edge", flat, flat, centre_xy_m=(0.0, 0.0), grid_size=5,
                                            grid_spacing_m=5.0, metres_per_unit=10.0, science_blind_stride=1)
            """
        )
    )
    problems = check_plugin("terrain", f"{tmp_path / 'edge.py'}:edge")
    assert any("one grid spacing" in p for p in problems), problems


def test_a_bad_kind_or_spec_is_a_user_error():
    assert main(["check", "gadget", "x"]) == 2
    assert main(["check", "rover", "curiosity"]) == 2
    with pytest.raises(UserError, match="unknown rover 'curiosity'; expected one of mgru3, sojourner, viper"):
        check_plugin("rover", "curiosity")


class _Zigzag:
    def reset(self, grid, start, rng):
        self.order = iter(range(grid.size))
        self.grid = grid

    def propose(self, obs):
        return tuple(self.grid.xy_m[next(self.order)])


def test_register_makes_a_name_that_lists_and_resolves():
    register("strategy", "zigzag-test", _Zigzag, "every cell in order")
    try:
        assert "zigzag-test" in registry("strategy").names()
        assert isinstance(make_strategy("zigzag-test"), _Zigzag)
        with pytest.raises(UserError, match="already registered"):
            register("strategy", "zigzag-test", _Zigzag)
        with pytest.raises(UserError, match="already registered"):
            register("strategy", "snake", _Zigzag)
        with pytest.raises(
            UserError,
            match="unknown strategy .zig.; expected one of active, cost_aware, info_per_joule, lawnmower, snake, spiral, variance_per_cost, zigzag-test or module:Class",
        ):
            make_strategy("zig")
    finally:
        registry("strategy").unregister("zigzag-test")
    assert "zigzag-test" not in registry("strategy").names()


def test_an_installed_package_adds_plugins_through_entry_points(tmp_path):
    # A distribution on sys.path with an entry point, as `pip install` leaves one.
    (tmp_path / "zigzag_plugin.py").write_text(
        "class Zigzag:\n    def reset(self, grid, start, rng):\n        self.i, self.grid = -1, grid\n"
        "    def propose(self, obs):\n        self.i += 1\n        return tuple(self.grid.xy_m[self.i])\n"
    )
    info = tmp_path / "zigzag_plugin-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: zigzag-plugin\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text("[rover_sim.strategies]\nzigzag = zigzag_plugin:Zigzag\n")
    code = (
        "from rover_sim.cli import main; import sys; "
        "sys.exit(main(['run', '--mode', 'grid', '--strategy', 'zigzag', '--samples', '12', '--no-render', "
        f"'--quiet', '--out', {str(tmp_path / 'run')!r}]))"
    )
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin"}
    listing = subprocess.run(
        [sys.executable, "-m", "rover_sim", "list"], env=env, capture_output=True, text=True
    )
    assert re.search(
        r"^\s+zigzag\s+zigzag_plugin:Zigzag \(entry point of zigzag-plugin\)", listing.stdout, re.M
    ), listing
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    document = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert [s["cell"] for s in document["samples"]] == list(range(12))


def test_a_registry_keeps_built_in_names_over_installed_ones(tmp_path, monkeypatch):
    fresh = Registry(
        "strategy", "rover_sim.strategies", {"snake": ("strategies.science_blind:Snake", "built in")}
    )
    monkeypatch.setattr(fresh, "_installed", {"snake": None})  # an entry point that tries to take the name
    assert fresh.plugins()["snake"].source == "built-in"


class _SteppedZigzag(_Zigzag):
    def options(self):
        return {"step": 1}


def test_labels_order_and_colours_come_from_the_plugins(tmp_path):
    from rover_sim.records.campaign_report import write_campaign_report
    from rover_sim.records.tables import strategy_label, summarise
    from rover_sim.registry import label_order, plugin_colour, plugin_label

    assert plugin_label("strategy", "active", {"horizon": "nn"}) == "AL-nn"
    assert plugin_label("strategy", "some/file.py:Walker", {}) == "Walker"
    assert label_order("strategy")[:5] == ["SB snake", "SB spiral", "AL-nn", "AL-local", "AL-global"]
    register("strategy", "zig-presented", _SteppedZigzag, label="ZZ-{step}", labels=["ZZ-1", "ZZ-2"])
    register("model", "plain-presented", "tests.conftest:NearestNeighbourModel", colour="#123456")
    try:
        assert strategy_label({"strategy": "zig-presented", "strategy_options": {"step": 2}}) == "ZZ-2"
        assert label_order("strategy")[-2:] == ["ZZ-1", "ZZ-2"]
        assert plugin_colour("model", "plain-presented") == "#123456"
        # A campaign of the registered plugins: the report's rows carry their labels.
        out = tmp_path / "c"
        for seed in (0, 1):
            main(["run", "--mode", "grid", "--strategy", "zig-presented", "--model", "plain-presented",
                  "--samples", "12", "--seed", str(seed), "--no-render", "--quiet",
                  "--out", str(out / "trials" / f"t{seed}")])  # fmt: skip
        written = write_campaign_report(out, figures=False)
        assert "| parabola | PLAIN-PRESENTED | ZZ-1 |" in written["summary_md"].read_text()
        documents = [json.loads((out / "trials" / f"t{s}" / "metrics.json").read_text()) for s in (0, 1)]
        assert [row["strategy"] for row in summarise(documents)] == ["ZZ-1"]
        with pytest.raises(UserError, match="unknown presentation"):
            register("model", "badly-presented", _Zigzag, color="red")
    finally:
        registry("strategy").unregister("zig-presented")
        registry("model").unregister("plain-presented")


def test_generic_layers_name_no_built_in_plugin():
    # Labels, colours and orders come from the plugins; these layers must not know them.
    names = re.compile(r"[\"'](gp|bnn|snake|spiral|active|AL-\w+|SB \w+)[\"']")
    for layer in ("episode", "sim", "records"):
        for path in sorted((ROOT / "rover_sim" / layer).rglob("*.py")):
            found = [m.group(0) for m in names.finditer(path.read_text())]
            assert not found, f"{path.relative_to(ROOT)} names plugins {found}"
