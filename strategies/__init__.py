"""Strategies: where to sample next. See `strategies.base.Strategy` for the contract.

The registry maps a name to a ``"module:Class"`` entry point; `rover_sim.registry`
resolves them, and also loads user strategies given as ``package.module:Class`` or
``path/to/file.py:Class``.
"""

from strategies.base import Grid, Observation, Strategy, StrategyError

#: Built-in strategy plugins: name -> ("module:attribute", one line for `rover-sim list`, how
#: tables and figures show it: {"label": a template over its options, "label_values": what an
#: option's value reads as in it (other values: nothing), "labels": their order}).
#: Tables list them in this order; new ones go last, so that older tables keep theirs.
BUILTINS: dict[str, tuple[str, str, dict[str, object]]] = {
    "snake": (
        "strategies.science_blind:Snake",
        "science-blind boustrophedon, every d_sample-th cell (option: stride)",
        {"label": "SB snake"},
    ),
    "spiral": (
        "strategies.science_blind:Spiral",
        "science-blind spiral from the centre outwards, every d_sample-th cell (option: stride)",
        {"label": "SB spiral"},
    ),
    "active": (
        "strategies.active:ActiveLearner",
        "active learner: step toward the largest variance in the horizon (option: horizon nn|local|global)",
        {"label": "AL-{horizon}", "labels": ["AL-nn", "AL-local", "AL-global"]},
    ),
    "variance_per_cost": (
        "strategies.cost_aware:VariancePerCost",
        "the follow-up paper's baseline: variance over the predicted cost of the leg (option: horizon)",
        {"label": "var/cost-{horizon}", "labels": ["var/cost-global", "var/cost-local", "var/cost-nn"]},
    ),
    "cost_aware": (
        "strategies.cost_aware:CostAware",
        "uncertainty reduction per predicted joule, risky legs refused "
        "(options: horizon, cost_weight, risk_limit, slip_limit, max_slope_deg, risk_model, neighbourhood)",
        {
            "label": "cost-aware{risk_model}{neighbourhood}",
            "label_values": {"risk_model": {False: " no-risk"}, "neighbourhood": {"sum": " sum"}},
            "labels": ["cost-aware", "cost-aware no-risk", "cost-aware sum"],
        },
    ),
    "lawnmower": (
        "strategies.science_blind:Lawnmower",
        "science-blind boustrophedon whose row and sample spacing fit the budget "
        "(options: stride, reserve_fraction, max_samples)",
        {"label": "SB lawnmower"},
    ),
    "info_per_joule": (
        "strategies.info_per_joule:InfoPerJoule",
        "expected fall of the integrated variance per expected joule (failures priced), in a "
        "safe set grown from legs driven safely, energy kept for a few more samples "
        "(options: horizon, risk_threshold, confidence, reserve_samples, max_slope_deg)",
        {"label": "info/J"},
    ),
}

__all__ = ["BUILTINS", "Grid", "Observation", "Strategy", "StrategyError"]
