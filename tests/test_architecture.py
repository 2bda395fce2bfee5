"""Dependencies point one way: terrains, models and strategies never import rover_sim,
strategies see only numpy, and only rover_sim may import MuJoCo."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Top-level modules each package may import, beyond the standard library and itself.
ALLOWED = {
    "terrains": {"numpy", "tifffile", "trimesh"},
    "models": {"numpy", "torch", "gpytorch", "linear_operator"},
    "strategies": {"numpy"},
}
PHYSICS = {"mujoco", "dm_control"}


def _imports(package: str) -> dict[str, set[str]]:
    found = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        names = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                names |= {alias.name.split(".")[0] for alias in node.names}
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names.add(node.module.split(".")[0])
        found[str(path.relative_to(ROOT))] = names
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_lower_layers_import_only_what_they_may(package):
    import sys

    stdlib = set(sys.stdlib_module_names) | {"__future__"}
    for path, names in _imports(package).items():
        foreign = names - stdlib - ALLOWED[package] - {package}
        assert not foreign, f"{path} imports {sorted(foreign)}"


def test_only_rover_sim_imports_mujoco():
    for package in [*ALLOWED, "scripts"]:
        for path, names in _imports(package).items():
            assert not (names & PHYSICS), f"{path} imports {sorted(names & PHYSICS)}"


def test_listing_names_imports_no_heavy_module():
    import subprocess
    import sys

    code = "import sys, models, strategies, terrains; print(sorted(m for m in ('torch','gpytorch','mujoco') if m in sys.modules))"
    result = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, check=True
    )
    assert result.stdout.strip() == "[]"
