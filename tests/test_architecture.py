"""Dependencies point one way.

Between the top-level packages: terrains, models and strategies never import rover_sim,
strategies see only numpy, and only rover_sim may import MuJoCo. Inside rover_sim, its
layers (below, lowest first) import only their own layer and the ones under it, lazy
imports inside functions included: an arrow back up is a failure here, not a review note.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Top-level modules each package may import, beyond the standard library and itself.
ALLOWED = {
    # rasterio: GDAL reads every raster (terrains.rasters); tifffile: the GeoTIFF writer and GeoKeys.
    "terrains": {"numpy", "tifffile", "trimesh", "rasterio"},
    "models": {"numpy", "torch", "gpytorch", "linear_operator"},
    "strategies": {"numpy"},
}
PHYSICS = {"mujoco", "dm_control"}

#: rover_sim's layers, lowest first: (name, the modules and packages in it).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "leaves",
        ("rover_sim", "rover_sim.errors", "rover_sim.files", "rover_sim.registry"),
    ),
    ("episode", ("rover_sim.episode",)),
    ("simulation", ("rover_sim.sim",)),
    ("records", ("rover_sim.records",)),
    ("orchestration", ("rover_sim.runs",)),
    ("interfaces", ("rover_sim.cli", "rover_sim.testing", "rover_sim.envs", "rover_sim.__main__")),
    # Runnable examples that use the interfaces as a user would.
    ("examples", ("rover_sim.examples",)),
)
#: The layers that may import MuJoCo (rendering is a record; the episode loop never steps physics).
MUJOCO_LAYERS = {"simulation", "records"}


def _module_name(path: Path, root: Path = ROOT) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported_modules(path: Path, root: Path = ROOT) -> set[str]:
    """Every module ``path`` imports, at the top or inside a function, as a dotted name."""
    names = set()
    module = _module_name(path, root)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {alias.name for alias in node.names}
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            names.add(base)
            names |= {f"{base}.{alias.name}" for alias in node.names}
    return names


def _imports(package: str) -> dict[str, set[str]]:
    """Top-level names each file of ``package`` imports."""
    return {
        str(path.relative_to(ROOT)): {name.split(".")[0] for name in _imported_modules(path)}
        for path in sorted((ROOT / package).rglob("*.py"))
    }


def layer_of(module: str) -> int | None:
    """The index in `LAYERS` of the most specific entry that holds ``module``."""
    best, best_length = None, -1
    for index, (_, members) in enumerate(LAYERS):
        for member in members:
            if (module == member or module.startswith(member + ".")) and len(member) > best_length:
                best, best_length = index, len(member)
    return best


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_lower_layers_import_only_what_they_may(package):
    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for path, names in _imports(package).items():
        foreign = names - stdlib - ALLOWED[package] - {package}
        assert not foreign, f"{path} imports {sorted(foreign)}"


def test_only_rover_sim_imports_mujoco():
    for package in [*ALLOWED, "scripts"]:
        for path, names in _imports(package).items():
            assert not (names & PHYSICS), f"{path} imports {sorted(names & PHYSICS)}"


def _rover_sim_files() -> list[Path]:
    return sorted((ROOT / "rover_sim").rglob("*.py"))


def test_every_rover_sim_module_has_a_layer():
    homeless = [_module_name(path) for path in _rover_sim_files() if layer_of(_module_name(path)) is None]
    assert not homeless, f"add these to a layer in LAYERS: {homeless}"


def test_every_module_the_layers_list_exists():
    listed = [module for _, members in LAYERS for module in members]
    missing = [
        module
        for module in listed
        if not (
            ROOT.joinpath(*module.split(".")).with_suffix(".py").exists()
            or ROOT.joinpath(*module.split(".")).is_dir()
        )
    ]
    assert not missing, f"LAYERS lists modules that do not exist: {missing}"


def test_no_rover_sim_import_runs_back_up_a_layer():
    upward = []
    for path in _rover_sim_files():
        here = _module_name(path)
        level = layer_of(here)
        for imported in _imported_modules(path):
            target = layer_of(imported) if imported.startswith("rover_sim.") else None
            if target is not None and level is not None and target > level:
                upward.append(f"{here} ({LAYERS[level][0]}) imports {imported} ({LAYERS[target][0]})")
    assert not upward, "imports that run back up:\n" + "\n".join(sorted(set(upward)))


#: ``module:NAME`` strings that may point up a layer, with why: Gymnasium's registry takes a
#: string entry point, and the package's front door registers the environment with it.
UPWARD_NAMES_ALLOWED = {("rover_sim", "rover_sim.envs.gym:ExploreEnv")}


def _named_targets(path: Path) -> set[str]:
    """The ``rover_sim.module:NAME`` strings in ``path`` (registry targets, entry points)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Constant) and isinstance(node.value, str):
            module, colon, name = node.value.partition(":")
            if colon and name.isidentifier() and module.startswith("rover_sim."):
                found.add(node.value)
    return found


def _upward_names(root: Path = ROOT) -> list[str]:
    upward = []
    for path in sorted((root / "rover_sim").rglob("*.py")):
        here = _module_name(path, root)
        level = layer_of(here)
        for target in _named_targets(path):
            there = layer_of(target.partition(":")[0])
            if (
                level is not None
                and there is not None
                and there > level
                and (here, target) not in UPWARD_NAMES_ALLOWED
            ):
                upward.append(f"{here} ({LAYERS[level][0]}) names {target!r} ({LAYERS[there][0]})")
    return upward


def test_no_module_name_string_points_back_up_a_layer():
    upward = _upward_names()
    assert not upward, "module:NAME strings that point back up:\n" + "\n".join(upward)


def test_the_name_check_sees_an_upward_string(tmp_path):
    (tmp_path / "rover_sim").mkdir()
    (tmp_path / "rover_sim" / "registry.py").write_text(
        'ROVERS = {"a": ("rover_sim.sim.rover:SOJOURNER", "")}\n'
    )
    assert _upward_names(tmp_path) == [
        "rover_sim.registry (leaves) names 'rover_sim.sim.rover:SOJOURNER' (simulation)"
    ]


def test_mujoco_stays_in_the_simulation_and_the_renderer():
    for path in _rover_sim_files():
        level = layer_of(_module_name(path))
        names = {name.split(".")[0] for name in _imported_modules(path)}
        if names & PHYSICS:
            assert LAYERS[level][0] in MUJOCO_LAYERS, (
                f"{path.relative_to(ROOT)} imports {sorted(names & PHYSICS)}"
            )


def test_the_layer_check_sees_an_upward_import(tmp_path):
    episode = tmp_path / "rover_sim" / "episode"
    episode.mkdir(parents=True)
    (episode / "loop.py").write_text("def f():\n    from rover_sim.sim.physics import PhysicsMover\n")
    (episode / "__init__.py").write_text("from .loop import f\n")
    found = _imported_modules(episode / "loop.py", tmp_path)
    assert "rover_sim.sim.physics" in found
    assert layer_of("rover_sim.sim.physics") > layer_of("rover_sim.episode.loop")
    relative = _imported_modules(episode / "__init__.py", tmp_path)
    assert relative == {"rover_sim.episode.loop", "rover_sim.episode.loop.f"}


def _modules_loaded_by(statement: str) -> set[str]:
    code = f"import sys; {statement}; print(' '.join(sorted(sys.modules)))"
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    return set(result.stdout.split())


def test_listing_names_imports_no_heavy_module():
    loaded = _modules_loaded_by("import models, strategies, terrains, rover_sim.registry")
    assert not loaded & {"torch", "gpytorch", "mujoco"}


def test_reading_records_needs_no_physics():
    loaded = _modules_loaded_by(
        "import rover_sim.records.report, rover_sim.records.tables, rover_sim.records.campaign_report"
    )
    assert not loaded & {"mujoco", "dm_control"}, "reports add up numbers; they must not load MuJoCo"
