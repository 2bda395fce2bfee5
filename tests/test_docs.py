"""The reference pages in docs/ say what the code does: every key of metrics.json is
documented, and every documented key is written."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from rover_sim.cli import main

ROOT = Path(__file__).resolve().parents[1]
PAGE = (ROOT / "docs" / "metrics.md").read_text()
#: Keys written only when there is something to say.
OPTIONAL = {"null_reasons", "rejected_waypoint", "body", "cost", "soil_draw"}


def _tables() -> list[list[tuple[str, str]]]:
    """(key cell, meaning cell) rows of each Markdown table on the page, in order."""
    tables, rows = [], []
    for line in PAGE.splitlines() + [""]:
        if line.startswith("| ") and not line.startswith("| key") and not line.startswith("|---"):
            key, meaning = line.strip("|").split("|", 1)
            rows.append((key.strip(), meaning.strip()))
        elif rows:
            tables.append(rows)
            rows = []
    return tables


def _names(text: str) -> set[str]:
    return set(re.findall(r"`([A-Za-z_][\w.\[\]]*)`", text)) - {"null"}


def _documented() -> dict[str, set[str]]:
    grid_table, physics_table = _tables()
    top = {n for key, _ in grid_table for n in _names(key)}
    physics = {n for key, _ in physics_table for n in _names(key) if "." not in n}
    meaning = {key: text for key, text in grid_table + physics_table}
    sample_row = next(text for key, text in grid_table if key == "`samples`")
    sample = set(re.search(r"\{([^}]*)\}", sample_row).group(1).replace(" ", "").split(",")) | _names(
        sample_row
    )
    return {
        "grid": top,
        "physics": top | physics,
        "sample": sample,
        "convergence": {n for n in _names(meaning["`convergence`"])},
        "physics convergence": {
            n.split(".", 1)[1]
            for key, _ in physics_table
            for n in _names(key)
            if n.startswith("convergence.")
        },
        # The leg's keys, and its own copy of the sample's `reached`.
        "leg": _names(meaning["`samples[i].reached`, `samples[i].leg`"]) | {"reached"},
    }


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp("docs")
    common = ["--terrain", "parabola", "--samples", "12", "--no-render", "--quiet"]
    assert main(["run", "--mode", "grid", *common, "--out", str(out / "grid")]) == 0
    assert main(["run", *common, "--out", str(out / "physics")]) == 0
    return {mode: json.loads((out / mode / "metrics.json").read_text()) for mode in ("grid", "physics")}


@pytest.mark.parametrize("mode", ["grid", "physics"])
def test_every_top_level_key_is_documented_and_written(runs, mode):
    documented = _documented()[mode]
    written = set(runs[mode])
    assert written - documented == set(), (
        f"written but not in docs/metrics.md: {sorted(written - documented)}"
    )
    assert documented - written - OPTIONAL == set(), (
        f"documented but not written: {sorted(documented - written)}"
    )


def test_every_sample_leg_and_convergence_key_is_documented_and_written(runs):
    documented = _documented()
    physics = runs["physics"]
    for sample in physics["samples"]:
        assert set(sample) - OPTIONAL == documented["sample"] - OPTIONAL | {"leg"}
        assert set(sample["leg"]) == documented["leg"]
    for sample in runs["grid"]["samples"]:
        assert set(sample) - OPTIONAL == documented["sample"] - OPTIONAL
    assert set(runs["grid"]["convergence"]) == documented["convergence"]
    assert set(physics["convergence"]) == documented["convergence"] | documented["physics convergence"]


def test_the_page_names_the_keys_the_issue_found_untested():
    documented = _documented()
    assert {"slip", "gravity_m_s2", "timestep_s", "null_reasons"} <= documented["physics"]
    assert {"cell", "reached", "rejected_waypoint"} <= documented["sample"]


def test_the_readmes_mcap_table_is_the_logs_topics_and_schemas():
    from rover_sim.records.film import RunFilm
    from rover_sim.records.schemas import CAMERA_TOPIC_PREFIX, TOPIC_SCHEMAS

    readme = (ROOT / "README.md").read_text()
    documented = {}
    for line in readme.splitlines():
        if line.startswith("| `/"):
            topics_cell, schemas_cell = line.strip("|").split("|")[:2]
            topics = re.findall(r"`(/[^`]+)`", topics_cell)
            schemas = re.findall(r"`([\w.]+)`", schemas_cell)
            documented.update(
                zip(topics, schemas * len(topics) if len(schemas) == 1 else schemas, strict=True)
            )
    cameras = {CAMERA_TOPIC_PREFIX + name: "foxglove.CompressedImage" for name in RunFilm.CAMERAS}
    assert documented == {**TOPIC_SCHEMAS, **cameras}
