"""Each run option is defined once, and the CLI, the checks, the campaign keys and the docs
come from that definition."""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import pytest

from rover_sim.errors import UserError
from rover_sim.runs.campaign import load_campaign
from rover_sim.runs.options import (
    DOCS_HEADER,
    RunConfig,
    add_flags,
    campaign_keys,
    config_from_flags,
    markdown_table,
    option,
    run_options,
)

ROOT = Path(__file__).resolve().parents[1]


def test_the_docs_table_is_the_definition():
    page = (ROOT / "docs" / "run-options.md").read_text()
    assert page == DOCS_HEADER + markdown_table() + "\n", (
        "docs/run-options.md is stale: python -m rover_sim.runs.options > docs/run-options.md"
    )


def test_every_field_of_the_run_configuration_is_a_described_option():
    names = [o.name for o in run_options()]
    assert names == [f.name for f in dataclasses.fields(RunConfig)]
    flags = [o.spec.flag for o in run_options() if o.spec.flag]
    assert len(flags) == len(set(flags)), "two options share a flag"
    for run_option in run_options():
        assert run_option.spec.help, run_option.name
        assert run_option.spec.campaign in ("top", "strategy", "terrain", None), run_option.name


@dataclasses.dataclass(frozen=True)
class _WithWheelRadius(RunConfig):
    """A run configuration with one option more, added the one way the docs describe."""

    wheel_radius_m: float | None = option(
        help="wheel radius", flag="--wheel-radius", unit="m", low=0, low_open=True, high=2.0,
        group="physics", physics_only=True,
    )  # fmt: skip


def _parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(exit_on_error=False)
    add_flags(parser, config_type=_WithWheelRadius)
    return parser.parse_args(argv)


def test_an_option_added_in_one_place_appears_everywhere():
    # The CLI has its flag, with its unit in the help.
    parser = argparse.ArgumentParser()
    add_flags(parser, config_type=_WithWheelRadius)
    assert "--wheel-radius" in parser.format_help() and "[m]" in parser.format_help()
    config = config_from_flags(_parse(["--wheel-radius", "0.25"]), config_type=_WithWheelRadius)
    assert config.wheel_radius_m == 0.25
    config.validate()
    # The checks come from its range and its mode.
    with pytest.raises(UserError, match=r"--wheel-radius \(wheel_radius_m\) must be in \(0, 2\] m, got 3.0"):
        config_from_flags(_parse(["--wheel-radius", "3"]), config_type=_WithWheelRadius).validate()
    with pytest.raises(UserError, match="--wheel-radius apply to --mode physics only"):
        config_from_flags(
            _parse(["--wheel-radius", "0.2", "--mode", "grid"]), config_type=_WithWheelRadius
        ).validate()
    # A campaign may set it, and the docs list it.
    assert "wheel_radius_m" in campaign_keys("top", config_type=_WithWheelRadius)
    assert "| `wheel_radius_m` | `--wheel-radius` | `wheel_radius_m` | float | m |" in markdown_table(
        _WithWheelRadius
    )
    # The base configuration is untouched.
    assert "wheel_radius_m" not in campaign_keys("top")


def test_flags_left_out_keep_the_definitions_defaults():
    parser = argparse.ArgumentParser()
    add_flags(parser)
    assert config_from_flags(parser.parse_args([])) == RunConfig()
    assert RunConfig().seed_samples == 10 and RunConfig().frame_rate_hz == 0.5 and RunConfig().render


def test_the_no_render_flag_turns_rendering_off():
    parser = argparse.ArgumentParser()
    add_flags(parser)
    assert config_from_flags(parser.parse_args(["--no-render"])).render is False


@pytest.mark.parametrize(
    ("key", "value", "fragment"),
    [
        ("samples", "'many'", "'samples' must be a whole number, got 'many'"),
        ("samples", "true", "'samples' must be a whole number, got True"),
        ("gravity_m_s2", "-3.7", "'gravity_m_s2' must be > 0 m/s², got -3.7"),
        ("frame_rate_hz", "0", "'frame_rate_hz' must be > 0 Hz, got 0"),
        ("timestep_s", "0.5", r"'timestep_s' must be in \(0, 0.01\] s, got 0.5"),
        ("render", "1", "'render' must be true or false, got 1"),
        ("mode", "'fly'", "unknown mode 'fly'; expected one of physics, grid"),
    ],
)
def test_campaign_keys_are_checked_by_the_definition(tmp_path, key, value, fragment):
    path = tmp_path / "c.toml"
    path.write_text(
        f"terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\n{key} = {value}\n[[strategies]]\nname = 'snake'\n"
    )
    with pytest.raises(UserError, match=fragment):
        load_campaign(path)


def test_every_campaign_key_of_the_definition_reaches_the_trials(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\nmode = 'physics'\nsamples = 12\n"
        "gravity_m_s2 = 3.71\nframe_rate_hz = 2.0\ntimestep_s = 0.004\nspeed_limit_m_s = 0.1\n"
        "[[strategies]]\nname = 'active'\nhorizon = 'nn'\n"
    )
    (trial,) = load_campaign(path)
    config = trial.config
    assert (config.gravity_m_s2, config.frame_rate_hz, config.timestep_s, config.speed_limit_m_s) == (
        3.71,
        2.0,
        0.004,
        0.1,
    )
    assert (config.samples, config.horizon) == (12, "nn")


def test_an_unknown_campaign_key_lists_the_accepted_ones(tmp_path):
    path = tmp_path / "c.toml"
    path.write_text(
        "terrains = ['parabola']\nmodels = ['gp']\nseeds = [0]\ncolour = 'red'\n[[strategies]]\nname = 'snake'\n"
    )
    with pytest.raises(UserError) as caught:
        load_campaign(path)
    message = str(caught.value)
    assert "unknown key 'colour'" in message
    for key in [*campaign_keys("top"), "terrains", "models", "seeds", "strategies"]:
        assert key in message, key


def test_the_body_sets_gravity_and_is_recorded(tmp_path):
    from rover_sim.cli import main

    out = tmp_path / "mars"
    assert (
        main(["run", "--body", "mars", "--samples", "10", "--no-render", "--quiet", "--out", str(out)]) == 0
    )
    document = json.loads((out / "metrics.json").read_text())
    assert (document["body"], document["gravity_m_s2"]) == ("mars", 3.71)
    with pytest.raises(UserError, match="--body mars and --gravity 3 both set gravity"):
        RunConfig(body="mars", gravity_m_s2=3.0).validate()
    with pytest.raises(UserError, match="--body apply to --mode physics only"):
        RunConfig(mode="grid", body="moon").validate()
    with pytest.raises(UserError, match="unknown body 'venus'; expected one of moon, mars, earth"):
        RunConfig(body="venus").validate()
