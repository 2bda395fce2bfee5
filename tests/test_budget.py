"""Exploring on a budget: the ledger, budgets that end runs, the observation's new fields,
the online leg-cost model and the cost-aware learners."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from rover_sim.episode import grid_of
from rover_sim.episode.budget import Budget, EnergyLedger, PowerModel
from rover_sim.errors import UserError
from rover_sim.runs.options import RunConfig
from rover_sim.runs.run import execute
from rover_sim.sim.costs import leg_cost_prior
from rover_sim.sim.rover import MGRU3, SOJOURNER
from rover_sim.sim.soil import LUNAR_REGOLITH
from strategies.active import ActiveLearner
from strategies.base import BudgetLeft, Leg, Observation, TerrainView
from strategies.cost_aware import CostAware, VariancePerCost
from strategies.costs import LegCostModel

POWER = PowerModel(
    motor_efficiency=0.8,
    gear_efficiency=0.5,
    motor_no_load_w=1.0,
    hotel_w=10.0,
    measurement_time_s=30.0,
    measurement_w=2.0,
    computer_flop_per_s=1e6,
    computer_w=4.0,
)

#: A small ramp run in physics mode: a few seconds a run.
RAMP = {"terrain": "ramp", "terrain_options": {"slope_deg": 5.0, "grid_size": 5}, "render": False}


def _run(**options) -> dict:  # type: ignore[no-untyped-def]
    return execute(RunConfig(**{**RAMP, **options}), None)


# -- the books -----------------------------------------------------------------------------


def test_the_ledger_prices_each_term_by_hand():
    ledger = EnergyLedger(Budget(), POWER)
    own = ledger.add_sample(distance_m=2.0, drive_j=50.0, drive_s=20.0, fit_flop=3e6)
    # compute: 3e6 FLOP at 1e6 FLOP/s = 3 s; hotel over 20 + 30 + 3 s.
    assert own == pytest.approx(
        {
            "drive_j": 50.0,
            "hotel_j": 530.0,
            "measurement_j": 60.0,
            "compute_j": 12.0,
            "drive_s": 20.0,
            "measurement_s": 30.0,
            "compute_s": 3.0,
            "recovery_j": 0.0,
            "recovery_s": 0.0,
        }  # fmt: skip
    )
    ledger.add_sample(distance_m=1.0, drive_j=10.0, drive_s=5.0)
    assert ledger.energy_j == pytest.approx(652.0 + 10 + 350 + 60)
    assert ledger.time_s == pytest.approx(88.0)
    assert ledger.distance_m == [2.0, 3.0]
    assert POWER.drive_w(40.0, 2) == pytest.approx(40 / 0.4 + 2.0)


def test_leg_limits_hold_back_one_measurement_and_braking():
    ledger = EnergyLedger(Budget(energy_j=10_000.0, time_s=200.0), POWER, brake_reserve_s=3.0)
    limits = ledger.leg_limits()
    assert limits.energy_j == pytest.approx(10_000 - (2 + 10) * 30 - 10 * 3)
    assert limits.time_s == pytest.approx(200 - 30 - 3)
    assert limits.distance_m is None
    assert ledger.spent() is None
    ledger.add_sample(distance_m=0.0, drive_j=0.0, drive_s=140.0)
    assert ledger.spent() == "time"  # 30 s left: not enough for another measurement and braking


@pytest.mark.parametrize(
    "bad",
    [{"motor_efficiency": 0.0}, {"gear_efficiency": 1.5}, {"hotel_w": -1.0}, {"computer_flop_per_s": 0.0}],
)
def test_a_power_model_refuses_impossible_constants(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        PowerModel(**{**POWER.as_dict(), **bad})


def test_every_rover_preset_states_its_power_and_sources():
    for rover in (SOJOURNER, MGRU3):
        assert rover.power.source
        assert 0 < rover.power.drive_efficiency < 1
    assert MGRU3.power.hotel_w > SOJOURNER.power.hotel_w


# -- budgets end runs ----------------------------------------------------------------------


def test_without_a_budget_the_sample_count_ends_the_run():
    document = _run(samples=11)
    assert document["ended_by"] == "samples"
    assert len(document["samples"]) == 11
    assert document["budget"] == {"energy_j": None, "time_s": None, "distance_m": None}
    terms = document["energy_terms_j"]
    total = [
        sum(v)
        for v in zip(*(terms[k] for k in ("drive_j", "hotel_j", "measurement_j", "compute_j")), strict=True)
    ]
    assert terms["total_j"] == pytest.approx(total)
    assert document["battery_energy_j"] == pytest.approx(total[-1])
    # The battery pays more than the motors' work: efficiency, no-load and the hotel load.
    assert terms["drive_j"][-1] > document["energy_j"][-1] / SOJOURNER.power.drive_efficiency
    assert document["power_model"]["hotel_w"] == SOJOURNER.power.hotel_w
    assert all(f is None for f in document["compute_flop"][:9]) and document["compute_flop"][10] > 0
    # Each sample's own terms add up to the cumulative ones.
    assert set(document["samples"][0]["cost"]) == {"drive_j", "hotel_j", "measurement_j", "compute_j",
                                                   "recovery_j", "drive_s", "measurement_s", "compute_s",
                                                   "recovery_s"}  # fmt: skip
    assert sum(s["cost"]["hotel_j"] for s in document["samples"]) == pytest.approx(terms["hotel_j"][-1])


def test_an_energy_budget_ends_the_run_when_it_is_spent():
    budget = 900.0
    document = _run(samples=25, budget_energy_j=budget)
    assert document["ended_by"] == "energy"
    assert len(document["samples"]) < 40
    spent = document["battery_energy_j"]
    last = {
        k: document["energy_terms_j"][k][-1] - (document["energy_terms_j"][k][-2]) for k in ("compute_j",)
    }
    # Every term counts; at most the last fit's computing (and its hotel load) runs over.
    compute_s = document["time_terms_s"]["compute_s"][-1] - document["time_terms_s"]["compute_s"][-2]
    assert spent <= budget + last["compute_j"] + SOJOURNER.power.hotel_w * compute_s + 1e-6
    # And it really was spent: less is left than another measurement and braking cost.
    assert budget - spent < SOJOURNER.power.measurement_j + SOJOURNER.power.hotel_w * 3.0 + 1.0
    final_leg = document["samples"][-1]["leg"]
    if final_leg["stopped_by"] == "energy":  # cut short on the way: sampled where it stopped
        assert not document["samples"][-1]["reached"]


def test_a_time_budget_ends_the_run_when_it_is_spent():
    budget = 500.0
    document = _run(samples=25, budget_time_s=budget)
    assert document["ended_by"] == "time"
    spent = document["mission_time_s"]
    compute_s = document["time_terms_s"]["compute_s"][-1] - document["time_terms_s"]["compute_s"][-2]
    assert spent <= budget + compute_s + 1e-6
    assert budget - spent < SOJOURNER.power.measurement_time_s + 3.0 + 0.1


def test_a_distance_budget_stops_the_rover_where_it_runs_out():
    budget = 7.0
    document = _run(samples=25, budget_distance_m=budget)
    assert document["ended_by"] == "distance"
    driven = document["driven_distance_m"][-1]
    # Checked every control period: at most one period's travel (0.2 m/s x 0.05 s) over.
    assert budget <= driven <= budget + 0.2 * 0.05 + 1e-6
    assert document["driven_distance_m"] == pytest.approx(document["physical_distance_m"])
    assert document["samples"][-1]["leg"]["stopped_by"] == "distance"
    assert not document["samples"][-1]["reached"]


def test_a_grid_distance_budget_stops_on_the_line_to_the_next_cell():
    document = _run(mode="grid", samples=25, budget_distance_m=10.0)
    assert document["ended_by"] == "distance"
    assert document["driven_distance_m"][-1] == pytest.approx(10.0)
    *_, before, last = document["samples"]
    planned = np.array(last["planned_xy"])
    # The last stop lies on the segment from the previous sample toward the planned cell.
    along = np.array(last["xy"]) - np.array(before["xy"])
    toward = planned - np.array(before["xy"])
    assert abs(along[0] * toward[1] - along[1] * toward[0]) < 1e-9
    assert 0 < np.linalg.norm(along) < np.linalg.norm(toward)
    assert "energy_terms_j" not in document


@pytest.mark.parametrize("flag", ["--budget-energy", "--budget-time"])
def test_grid_mode_refuses_energy_and_time_budgets_and_says_why(flag, capsys, tmp_path):
    from rover_sim.cli import main

    assert main(["run", "--mode", "grid", flag, "100", "--out", str(tmp_path / "g")]) == 2
    error = capsys.readouterr().err
    assert flag in error and "only the distance budget" in error and "Traceback" not in error
    assert not (tmp_path / "g").exists()
    assert main(["run", "--budget-energy", "-5", "--out", str(tmp_path / "n")]) == 2
    assert "must be > 0 J" in capsys.readouterr().err


def test_campaign_files_set_budgets(tmp_path):
    from rover_sim.runs.campaign import load_campaign

    (tmp_path / "c.toml").write_text(
        'name = "c"\nbudget_energy_j = 5e5\nbudget_time_s = 3600\nbudget_distance_m = 400\nterrains = ["parabola"]\n'
        'models = ["gp"]\nseeds = [0]\n[[strategies]]\nname = "cost_aware"\noptions = { cost_weight = 2 }\n'
    )
    (trial,) = load_campaign(tmp_path / "c.toml")
    assert trial.config.budget == Budget(energy_j=5e5, time_s=3600, distance_m=400)
    (tmp_path / "bad.toml").write_text(
        'name = "c"\nbudget_energy_j = "lots"\nterrains = ["parabola"]\nmodels = ["gp"]\nseeds = [0]\n'
        '[[strategies]]\nname = "snake"\n'
    )
    with pytest.raises(UserError, match="'budget_energy_j' must be a number"):
        load_campaign(tmp_path / "bad.toml")


# -- what a strategy sees ------------------------------------------------------------------


class _Recorder(ActiveLearner):
    """The paper's learner, keeping every observation it was shown."""

    def reset(self, grid, start_xy_m, rng):  # type: ignore[no-untyped-def]
        super().reset(grid, start_xy_m, rng)
        self.seen: list[Observation] = []

    def propose(self, observation):  # type: ignore[no-untyped-def]
        self.seen.append(observation)
        return super().propose(observation)


def _observed(mode: str, **options) -> list[Observation]:  # type: ignore[no-untyped-def]
    from rover_sim.episode import run_episode
    from rover_sim.registry import make_terrain
    from rover_sim.runs.run import build_parts
    from rover_sim.sim.physics import PhysicsMover

    config = RunConfig(**{**RAMP, "mode": mode, "samples": 12, **options})
    terrain = make_terrain("ramp", **RAMP["terrain_options"])
    _, _, model, rover, soil = build_parts(config, terrain)
    recorder = _Recorder()
    physics = mode == "physics"
    run_episode(
        terrain,
        model,
        recorder,
        seed=0,
        samples=12,
        mover=PhysicsMover(rover=rover, soil=soil) if physics else None,
        budget=config.budget,
        power=rover.power if physics else None,
        cost_prior=leg_cost_prior(rover, soil, gravity_m_s2=9.81, speed_m_s=0.2) if physics else None,
    )
    return recorder.seen


def test_the_observation_carries_the_orbital_map_the_legs_and_the_budget_left():
    from rover_sim.registry import make_terrain

    seen = _observed("physics", budget_energy_j=1e6)
    terrain = make_terrain("ramp", **RAMP["terrain_options"])
    m = terrain.num_cells
    view = seen[0].terrain
    for values in (view.elevation_m, view.slope_deg, view.aspect_deg, view.rough_slope_deg):
        assert values.shape == (m,) and values.dtype == np.float64
    np.testing.assert_allclose(view.elevation_m, terrain.height_at(terrain.grid_xy_m))
    # The ramp rises toward +x at 5 degrees: its slope faces west (downhill), 270 degrees.
    sloped = terrain.grid_xy_m[:, 0] > terrain.grid_xy_m[:, 0].min() + terrain.grid_spacing_m
    np.testing.assert_allclose(view.slope_deg[sloped], 5.0, atol=1e-6)
    np.testing.assert_allclose(view.aspect_deg[sloped], 270.0, atol=1e-6)
    assert np.all(view.rough_slope_deg >= 0) and np.all(view.rough_slope_deg <= 5.0 + 1e-6)
    energy_left = [o.budget_left.energy_j for o in seen]
    assert energy_left[0] == 1e6 and all(a > b for a, b in zip(energy_left, energy_left[1:], strict=False))
    assert all(o.budget_left.time_s is None and o.budget_left.distance_m is None for o in seen)
    for step, observation in enumerate(seen):
        assert len(observation.legs) == step
    legs = seen[-1].legs
    driven = [leg for leg in legs[1:] if leg.distance_m > 0.5]
    assert driven and all(leg.energy_j > 0 and leg.time_s > 0 for leg in driven)
    assert all(leg.fault is None or isinstance(leg.fault, str) for leg in legs)
    np.testing.assert_allclose(legs[3].start_xy_m, legs[2].end_xy_m)
    prior = seen[0].cost_prior
    assert prior is not None and prior.grade.shape == prior.energy_per_m_j.shape == prior.slip.shape
    assert np.all(np.diff(prior.energy_per_m_j[prior.grade >= 0]) > 0)  # climbing costs more


def test_in_grid_mode_legs_are_distances_and_there_is_no_cost_prior():
    seen = _observed("grid")
    legs = seen[-1].legs
    assert seen[-1].cost_prior is None
    assert all(leg.energy_j is None and leg.time_s is None for leg in legs)
    assert all(leg.distance_m == pytest.approx(np.linalg.norm(leg.end_xy_m - leg.start_xy_m)) for leg in legs)
    assert seen[-1].budget_left == BudgetLeft()


# -- the leg-cost model --------------------------------------------------------------------


def _view_of_a_ramp(grid, grade: float) -> TerrainView:  # type: ignore[no-untyped-def]
    elevation = grade * grid.xy_m[:, 0]
    flat = np.zeros(grid.size)
    return TerrainView(elevation, flat + math.degrees(math.atan(grade)), flat + 270.0, flat)


def test_the_cost_model_learns_what_legs_on_a_known_slope_really_cost(small_parabola):
    grid = grid_of(small_parabola)
    grade = 0.15
    view = _view_of_a_ramp(grid, grade)
    prior = leg_cost_prior(SOJOURNER, LUNAR_REGOLITH, gravity_m_s2=1.62, speed_m_s=0.2)
    model = LegCostModel(prior)
    rng = np.random.default_rng(0)

    def truth(distance_m: float) -> float:  # this rover pays 1.7 times what the prior says, plus 40 J a leg
        return 1.7 * (model.prior_energy_j(distance_m, grade) - prior.per_leg_j) + 40.0

    test_distances = [2.0, 5.0, 9.0]
    legs: list[Leg] = []
    errors = []
    for count in (0, 2, 5, 20):
        while len(legs) < count:
            start = grid.xy_m[rng.integers(grid.size)]
            end = start + np.array([rng.uniform(1.0, 8.0), 0.0])  # uphill, along +x
            distance = float(end[0] - start[0])
            energy = truth(distance) * (1 + 0.05 * rng.standard_normal())
            legs.append(Leg(start, end, distance, distance, energy, 10.0, None, None, None, True))
        model.update(tuple(legs), view, grid)
        errors.append(np.mean([abs(model.energy_j(d, grade) / truth(d) - 1) for d in test_distances]))
    assert errors[0] > 0.3  # the prior is off by far more than the noise
    assert errors[1] < errors[0] and errors[2] < errors[1]
    assert errors[-1] < 0.08


def test_the_slip_model_corrects_its_prior_from_measured_slip(small_parabola):
    grid = grid_of(small_parabola)
    grade = 0.1
    view = _view_of_a_ramp(grid, grade)
    model = LegCostModel(leg_cost_prior(MGRU3, LUNAR_REGOLITH, gravity_m_s2=1.62, speed_m_s=0.2))
    before = model.slip(grade)
    legs = tuple(
        Leg(
            np.array([x, 0.0]),
            np.array([x + 4.0, 0.0]),
            4.0,
            4.0,
            2000.0,
            20.0,
            before + 0.3,
            0.0,
            None,
            True,
        )
        for x in np.linspace(-8, 4, 8)
    )
    model.update(legs, view, grid)
    assert model.slip(grade) == pytest.approx(before + 0.3, abs=0.06)


# -- the cost-aware learners ---------------------------------------------------------------


NO_BUDGET = BudgetLeft()


def _observation(grid, variance, view, *, here, legs=(), prior=None, budget_left=NO_BUDGET):  # type: ignore[no-untyped-def]
    return Observation(
        grid=grid,
        step=20,
        position_xy_m=grid.xy_m[here],
        sampled_xy_m=grid.xy_m[[here]],
        planned_xy_m=grid.xy_m[[here]],
        sampled_values=np.zeros(1),
        sampled_cells=np.array([here]),
        mean=np.zeros(grid.size),
        variance=variance,
        terrain=view,
        legs=legs,
        budget_left=budget_left,
        cost_prior=prior,
    )


def test_cost_aware_refuses_a_cell_marked_too_risky_when_another_is_there(small_parabola):
    grid = grid_of(small_parabola)
    here = grid.nearest(np.zeros(2))
    flat = np.zeros(grid.size)
    lookup = grid.index_of_cells()
    row, col = (int(v) for v in grid.cells[here])

    def block(centre_col: int) -> list[int]:
        return [lookup[(row + dr, centre_col + dc)] for dr in (-1, 0, 1) for dc in (-1, 0, 1)]

    east, west = lookup[(row, col + 3)], lookup[(row, col - 3)]
    rough = flat.copy()
    rough[block(col + 3)] = 35.0  # a field of small craters where the variance is largest
    view = TerrainView(flat, flat, flat, rough)
    variance = np.zeros(grid.size)
    variance[block(col + 3)], variance[block(col - 3)] = 1.0, 0.8
    prior = leg_cost_prior(MGRU3, LUNAR_REGOLITH, gravity_m_s2=1.62, speed_m_s=0.2)
    observation = _observation(grid, variance, view, here=here, prior=prior)
    choices = {}
    for name, strategy in (
        ("cost_aware", CostAware(horizon="local")),
        ("blind", CostAware(horizon="local", max_slope_deg=math.inf)),
    ):
        strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
        choices[name] = grid.nearest(strategy.propose(observation))
    assert choices["blind"] == east  # without the risk model the best cell is the risky one
    assert choices["cost_aware"] == west


def test_cost_aware_steers_clear_of_where_a_leg_failed(small_parabola):
    grid = grid_of(small_parabola)
    here = grid.nearest(np.zeros(2))
    flat = np.zeros(grid.size)
    view = TerrainView(flat, flat, flat, flat)
    east = here + 1
    variance = np.full(grid.size, 0.1)
    variance[east] = 1.0
    failed = Leg(grid.xy_m[here], grid.xy_m[east], 2.0, 0.5, 500.0, 30.0, 0.7, 0.0, "stuck", False)
    strategy = CostAware(horizon="nn")
    strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    choice = grid.nearest(strategy.propose(_observation(grid, variance, view, here=here, legs=(failed,))))
    assert choice != east


def test_variance_per_cost_trades_variance_against_distance_in_grid_mode(small_parabola):
    grid = grid_of(small_parabola)
    here = grid.nearest(np.zeros(2))
    far = int(np.argmax(np.linalg.norm(grid.xy_m - grid.xy_m[here], axis=1)))
    near = here + 1
    variance = np.full(grid.size, 0.01)
    variance[far], variance[near] = 1.0, 0.5
    strategy = VariancePerCost()
    strategy.reset(grid, grid.xy_m[here], np.random.default_rng(0))
    # The far cell has twice the variance but lies over five times as far: the near one wins.
    assert grid.nearest(strategy.propose(_observation(grid, variance, None, here=here))) == near


def test_cost_aware_options_are_checked():
    from strategies.base import StrategyError

    with pytest.raises(StrategyError, match="cost_weight must be a number >= 0"):
        CostAware(cost_weight=-1)
    with pytest.raises(StrategyError, match="slip_limit"):
        CostAware(slip_limit="high")
    with pytest.raises(StrategyError, match="nn, local, global"):
        VariancePerCost(horizon="far")


@pytest.mark.parametrize("model", ["gp", "bnn"])
def test_the_cost_aware_learners_run_with_either_science_model(model, tmp_path):
    options = {"iterations": 200, "mc_samples": 50} if model == "bnn" else {}
    for strategy in ("cost_aware", "variance_per_cost"):
        document = _run(
            samples=13, strategy=strategy, model=model, model_options=options, soil="lunar-regolith"
        )
        assert len(document["samples"]) == 13
        assert document["compute_flop"][-1] > 0
        assert document["energy_terms_j"]["compute_j"][-1] > 0
    json.dumps(document)  # every value is JSON (no NaN)


# -- the campaign report -------------------------------------------------------------------


def test_the_sign_flip_test_is_exact():
    from rover_sim.records.campaign_report import sign_flip_p

    assert sign_flip_p([1.0, 1.0, 1.0, 1.0]) == pytest.approx(2 / 16)  # all + or all -
    assert sign_flip_p([1.0, -1.0]) == 1.0
    assert sign_flip_p([]) != sign_flip_p([])  # NaN: nothing to test
    assert sign_flip_p([3.0, 2.0, 2.5, 1.0, 4.0, 2.0]) == pytest.approx(2 / 64)


def test_the_campaign_report_plots_error_against_energy_and_pairs_the_strategies(tmp_path):
    from rover_sim.records.campaign_report import write_campaign_report

    for strategy in ("active", "cost_aware"):
        for seed in (0, 1):
            config = RunConfig(**{**RAMP, "samples": 14, "strategy": strategy, "seed": seed,
                                  "budget_energy_j": 3000.0})  # fmt: skip
            execute(config, tmp_path / f"{strategy}-{seed}")
    written = write_campaign_report(tmp_path)
    names = {path.name for path in written["figures"]}
    assert {"fig14_rms_vs_energy.png", "fig15_final_rms_vs_energy.png"} <= names
    assert all((tmp_path / "report" / name).stat().st_size > 0 for name in names)
    paired = (tmp_path / "report" / "paired.md").read_text()
    assert "| ramp | GP | AL-local | cost-aware | 2 |" in paired
    summary = (tmp_path / "report" / "summary.md").read_text()
    assert "battery (kJ)" in summary and "ended by budget (trials)" in summary


def test_the_report_rebuilds_the_energy_from_the_log_alone(tmp_path):
    from rover_sim.records.report import write_report

    config = RunConfig(**{**RAMP, "samples": 20, "soil": "lunar-regolith", "budget_energy_j": 2500.0})
    document = execute(config, tmp_path / "run")
    _, _, rebuilt = write_report(tmp_path / "run")
    assert rebuilt["ended_by"] == document["ended_by"] == "energy"
    assert rebuilt["budget"] == document["budget"]
    for key in ("energy_terms_j", "time_terms_s", "battery_energy_j", "mission_time_s", "rms_energy_auc",
                "failed_legs_per_km", "driven_distance_m", "compute_flop"):  # fmt: skip
        assert rebuilt[key] == document[key], key  # the same sums of the same numbers
    assert [s.get("cost") for s in rebuilt["samples"]] == [s["cost"] for s in document["samples"]]


def test_the_shipped_budget_campaign_loads_with_its_documented_slices():
    from pathlib import Path

    from rover_sim.runs.campaign import load_campaign
    from rover_sim.runs.campaign.spec import select

    path = Path(__file__).resolve().parents[1] / "scripts" / "campaigns" / "budget.toml"
    trials = load_campaign(path)
    gp = select(trials, ["models=gp"])
    assert len(gp) == 120 and {t.config.seed for t in gp} == set(range(10))
    bnn = select(trials, ["models=bnn", "seeds=0,1,2", "terrains=lunar-3km",
                          "strategies=active-local,variance_per_cost,cost_aware"])  # fmt: skip
    assert len(bnn) == 9 and bnn[0].config.model_options == {"iterations": 2000, "mc_samples": 200}
    for trial in trials:
        assert trial.config.budget == Budget(energy_j=1e6)
        assert (trial.config.rover, trial.config.soil, trial.config.body) == (
            "mgru3",
            "lunar-regolith",
            "moon",
        )
    # The command lines in the file's comments are the ones tested here.
    text = path.read_text()
    assert "--only models=gp" in text and "strategies=active-local,variance_per_cost,cost_aware" in text


def test_the_cost_model_improves_on_its_prior_when_the_truth_lies_outside_its_linear_family(small_parabola):
    # The model is linear in (1, d e_prior(g), d max(g, 0)); this rover's legs cost more per
    # metre the longer they are (d^1.4), which no weights of that family reproduce.
    grid = grid_of(small_parabola)
    grade = 0.1
    view = _view_of_a_ramp(grid, grade)
    prior = leg_cost_prior(SOJOURNER, LUNAR_REGOLITH, gravity_m_s2=1.62, speed_m_s=0.2)
    model = LegCostModel(prior)
    rng = np.random.default_rng(1)

    def truth(distance_m: float) -> float:
        per_m = model.prior_energy_j(1.0, grade) - prior.per_leg_j
        return 0.8 * per_m * distance_m**1.4 + 2.0 * prior.per_leg_j

    test_distances = np.linspace(1.5, 8.0, 8)
    legs: list[Leg] = []
    for _ in range(30):
        start = grid.xy_m[rng.integers(grid.size)]
        distance = float(rng.uniform(1.0, 8.0))
        end = start + np.array([distance, 0.0])
        legs.append(Leg(start, end, distance, distance, truth(distance) * (1 + 0.05 * rng.standard_normal()),
                        10.0, None, None, None, True))  # fmt: skip
    prior_error = np.mean([abs(model.prior_energy_j(d, grade) / truth(d) - 1) for d in test_distances])
    model.update(tuple(legs), view, grid)
    learned = [model.energy_j(d, grade) for d in test_distances]
    error = np.mean([abs(e / truth(d) - 1) for e, d in zip(learned, test_distances, strict=True)])
    assert prior_error > 0.25
    assert error < 0.5 * prior_error and error < 0.12
    assert all(e > 0 for e in learned)


def test_the_drive_energy_is_the_motors_work_through_their_efficiency_plus_their_no_load_losses():
    # By hand, leg by leg on flat rigid ground: battery drive energy = mechanical work /
    # (motor x gearhead efficiency) + no-load power x turning drive motors x time. The
    # wheels turn for most of a leg (not while the rover settles at the end).
    document = _run(samples=11, terrain_options={"slope_deg": 0.0, "grid_size": 5})
    power, motors = SOJOURNER.power, len(SOJOURNER.wheel_names)
    shares = []
    for sample in document["samples"][1:]:
        leg, cost = sample["leg"], sample["cost"]
        no_load_j = leg["drive_energy_j"] - leg["energy_j"] / power.drive_efficiency
        shares.append(no_load_j / (power.motor_no_load_w * motors * leg["drive_time_s"]))
        assert cost["drive_j"] == leg["drive_energy_j"] and cost["drive_s"] == leg["drive_time_s"]
        assert cost["hotel_j"] == pytest.approx(
            power.hotel_w * (leg["drive_time_s"] + power.measurement_time_s + cost["compute_s"])
        )
        assert cost["measurement_j"] == pytest.approx(power.measurement_w * power.measurement_time_s)
    assert min(shares) > 0.6 and max(shares) <= 1.0 + 1e-9, shares


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--budget-energy", "nan"], "must be a finite number, got nan"),
        (["--budget-energy", "inf"], "must be a finite number, got inf"),
        (["--budget-time", "nan"], "must be a finite number, got nan"),
        (["--budget-energy", "0"], "> 0"),
        (
            ["--budget-energy", "100"],
            "--budget-energy 100 J cannot pay for one measurement (240 J on sojourner",
        ),
        (["--budget-time", "30"], "--budget-time 30 s cannot pay for one measurement (60 s on sojourner)"),
    ],
)
def test_a_budget_that_is_not_a_number_or_cannot_pay_for_one_measurement_is_refused(flags, message, tmp_path,
                                                                                      capsys):  # fmt: skip
    from rover_sim.cli import main

    code = main(["run", "--terrain", "ramp", "--samples", "11", "--no-render", "--out", str(tmp_path / "run"),
                 *flags])  # fmt: skip
    error = capsys.readouterr().err
    assert code == 2 and message in error and "Traceback" not in error
    assert not (tmp_path / "run").exists()
