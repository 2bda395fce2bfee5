"""metrics.json has a schema in code (`rover_sim.records.metrics_file`), and
docs/metrics.schema.json is its JSON Schema: every kind of run validates against it with an
independent validator, the readers read through the typed form, and older files still read."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import jsonschema
import pytest

from rover_sim.cli import main
from rover_sim.records.metrics_file import SCHEMA_VERSION, MetricsDocument, read_metrics, schema_text

ROOT = Path(__file__).resolve().parents[1]
SCHEMA_FILE = ROOT / "docs" / "metrics.schema.json"
PINNED = sorted((ROOT / "tests" / "data" / "same_results").glob("*.json"))


@pytest.fixture(scope="module")
def validator():
    schema = json.loads(SCHEMA_FILE.read_text())
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _errors(validator, document) -> list[str]:  # type: ignore[no-untyped-def]
    return [f"{e.json_path}: {e.message[:300]}" for e in validator.iter_errors(document)]


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """One run of each kind: grid, grid stopped by a distance budget, physics stopped by an
    energy budget, and an environment's episode."""
    out = tmp_path_factory.mktemp("schema")
    common = ["--terrain", "parabola", "--no-render", "--quiet"]
    kinds = {
        "grid": ["--mode", "grid", "--samples", "14"],
        "grid-budget": ["--mode", "grid", "--samples", "40", "--budget-distance", "60"],
        "physics-budget": ["--samples", "13", "--budget-energy", "3000", "--seed", "1"],
    }
    for kind, options in kinds.items():
        assert main(["run", *common, *options, "--out", str(out / kind)]) == 0, kind
    import gymnasium

    import rover_sim.envs.gym  # noqa: F401  (registers rover_sim/Explore-v0)

    env = gymnasium.make(
        "rover_sim/Explore-v0", mode="grid", terrain="parabola", samples=12, out=str(out / "env")
    )
    env.reset(seed=3)
    terminated = truncated = False
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
    env.close()
    folders = {kind: out / kind for kind in kinds}
    folders["env"] = next(p.parent for p in (out / "env").rglob("metrics.json"))
    return {kind: json.loads((folder / "metrics.json").read_text()) for kind, folder in folders.items()}


def test_the_schema_file_is_generated_from_the_code():
    assert SCHEMA_FILE.read_text() == schema_text(), (
        "docs/metrics.schema.json is stale: python -m rover_sim.records.metrics_file > docs/metrics.schema.json"
    )


@pytest.mark.parametrize("kind", ["grid", "grid-budget", "physics-budget", "env"])
def test_every_kind_of_run_validates_against_the_schema(runs, validator, kind):
    document = runs[kind]
    assert document["schema_version"] == SCHEMA_VERSION
    assert _errors(validator, document) == []


def test_the_runs_cover_what_the_schema_makes_optional(runs):
    # Each optional part of the file is in some run above, so the schema is tested on it.
    physics = runs["physics-budget"]
    assert physics["ended_by"] == "energy" and "energy_terms_j" in physics and "power_model" in physics
    assert all("leg" in s and "cost" in s for s in physics["samples"])
    grid = runs["grid-budget"]
    assert grid["ended_by"] == "distance"
    assert any(s.get("leg") == {"stopped_by": "distance"} for s in grid["samples"])
    assert "physical_distance_m" not in runs["grid"] and "leg" not in runs["grid"]["samples"][0]
    assert runs["env"]["strategy"] == "agent"


def test_the_typed_form_gives_back_the_file_it_read(runs):
    for kind, document in runs.items():
        assert MetricsDocument.from_json(document).to_json() == document, kind


def test_the_schema_refuses_what_a_run_never_writes(runs, validator):
    grid, physics = runs["grid"], runs["physics-budget"]
    broken = {
        "a physics run without its slip": {k: v for k, v in physics.items() if k != "slip"},
        "a grid run with physics metrics": {**grid, "slip": 0.1},
        "an unknown key": {**grid, "rmse": grid["rms"]},
        "a text where a number goes": {**grid, "rms": ["0.1"] * len(grid["rms"])},
        "an unknown mode": {**grid, "mode": "teleport"},
        "half of the battery's keys": {k: v for k, v in physics.items() if k != "battery_energy_j"},
        "another schema version": {**grid, "schema_version": SCHEMA_VERSION + 1},
    }
    sample = copy.deepcopy(physics)
    del sample["samples"][0]["leg"]["fault"]
    broken["a leg without its fault"] = sample
    for what, document in broken.items():
        assert _errors(validator, document), f"the schema takes {what}"


@pytest.mark.parametrize("path", PINNED, ids=[p.stem for p in PINNED])
def test_files_of_earlier_releases_read_through_the_typed_form(path):
    # The pinned records were written by earlier releases (schema version 1, some before
    # budgets, soils or the numerical mode); each reads, and the missing keys take the
    # values such a run had.
    document = json.loads(path.read_text())
    record = MetricsDocument.from_json(document)
    assert record.mode == document["mode"] and len(record.samples) == len(document["samples"])
    assert record.physical == (document["mode"] == "physics")
    old = {k: v for k, v in document.items() if k not in ("budget", "ended_by", "numerics", "projection")}
    older = MetricsDocument.from_json(old)
    assert older.ended_by == "samples" and older.budget.energy_j is None and older.numerics is None


def test_a_file_that_is_not_a_runs_metrics_is_a_user_error(tmp_path):
    from rover_sim.errors import UserError

    (tmp_path / "metrics.json").write_text(json.dumps({"samples": []}))
    with pytest.raises(UserError, match="not a run's metrics.json.*missing"):
        read_metrics(tmp_path)
    with pytest.raises(UserError, match="does not exist"):
        read_metrics(tmp_path / "nowhere")
