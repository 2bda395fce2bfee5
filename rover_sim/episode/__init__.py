"""The episode loop and its metrics: what one exploration run computes, with no physics.

`loop` is the loop itself (fit, predict, score, propose, move, measure) and the `Mover`
interface that a way of moving implements; `leg` the typed record of one leg; `metrics` holds the pure metric functions;
`lockstep` batches several episodes' model fits; `orbital` makes the orbital map, what a strategy knows of the terrain. Nothing here imports MuJoCo: the
physics mover lives one layer up, in `rover_sim.sim`, and plugs in as a `Mover`.
"""

from rover_sim.episode.leg import FAULTS, Fault, LegReport, StoppedBy
from rover_sim.episode.loop import (
    DEFAULT_SEED_SAMPLES,
    Episode,
    EpisodeCallback,
    EpisodeResult,
    Fitter,
    GridMover,
    Move,
    Mover,
    Sample,
    grid_of,
    run_episode,
)

__all__ = ["DEFAULT_SEED_SAMPLES", "FAULTS", "Episode", "EpisodeCallback", "EpisodeResult", "Fault", "Fitter",
           "GridMover", "LegReport", "Move", "Mover", "Sample", "StoppedBy", "grid_of", "run_episode"]  # fmt: skip
