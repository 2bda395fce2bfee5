"""Campaigns: many trials from one TOML file, run in worker processes, resumably.

`spec` reads the file format into trials; `runner` runs them (resume, lockstep groups,
progress, manifest); `backends` executes groups in local processes or on Ray.
"""

from rover_sim.runs.campaign.runner import DEFAULT_LOCKSTEP, campaign_table, lockstep_groups, run_campaign
from rover_sim.runs.campaign.spec import Trial, load_campaign, select

__all__ = ["DEFAULT_LOCKSTEP", "Trial", "campaign_table", "load_campaign", "lockstep_groups", "run_campaign",
           "select"]  # fmt: skip
