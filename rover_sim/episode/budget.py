"""What the battery pays, and the budgets a run spends: energy, mission time, distance.

Each sample costs, in this order: its leg (the drive motors through their efficiency and
no-load losses, and the hotel load while driving, both counted by the mover, which also
stops a leg where a budget runs out), the recovery of a leg that failed (the mission time
an extraction or a righting takes, `FailureCost`, and the hotel load over it), its
measurement (the instrument's time and power,
and the hotel load meanwhile), and the learner's fit and prediction that follow it (the
floating-point work the model reports, at a reference rover computer's rate and power,
and the hotel load meanwhile). Counting the learner's work, not its wall time, keeps a
run deterministic and independent of the machine it runs on.

`EnergyLedger` keeps the books: each sample's own terms (which the metrics cumulate,
`rover_sim.episode.metrics.budget_metrics`), what is left of each budget, and what the
next leg may spend.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = [
    "BUDGET_KEYS",
    "BUDGET_KINDS",
    "Budget",
    "EnergyLedger",
    "LegLimits",
    "PowerModel",
    "ENERGY_TERMS",
    "TIME_TERMS",
]

#: What can end a run: its sample count, or one of the budgets.
BUDGET_KINDS = ("energy", "time", "distance")
#: Each budget's key in `Budget.as_dict`, `EnergyLedger.left` and metrics.json, and its unit.
BUDGET_KEYS = {"energy": ("energy_j", "J"), "time": ("time_s", "s"), "distance": ("distance_m", "m")}
#: The battery energy terms, as metrics.json names them (each J, cumulative per sample).
ENERGY_TERMS = ("drive_j", "hotel_j", "measurement_j", "compute_j", "recovery_j")
#: The mission time terms (each s, cumulative per sample).
TIME_TERMS = ("drive_s", "measurement_s", "compute_s", "recovery_s")


@dataclass(frozen=True)
class PowerModel:
    """A rover's power system as its battery sees it: every constant with its unit.

    Attributes:
        motor_efficiency: electrical to mechanical power of a motor at its working point.
        gear_efficiency: the gearhead's, mechanical power in to power out.
        motor_no_load_w: electrical power of each drive motor while it turns, on top of
            the work it does (friction, eddy and copper losses at no load), W.
        hotel_w: avionics, heaters and radio, drawn all the time (driving or stopped), W.
        measurement_time_s: how long one science measurement takes, s.
        measurement_w: the instrument's power while it measures, W (the hotel load is
            counted apart).
        computer_flop_per_s: sustained floating-point rate of the reference rover
            computer, FLOP/s.
        computer_w: the computer's power while the learner runs, beyond what the hotel
            load already holds for it when idle, W.
        source: where the figures come from.
    """

    motor_efficiency: float
    gear_efficiency: float
    motor_no_load_w: float
    hotel_w: float
    measurement_time_s: float
    measurement_w: float
    computer_flop_per_s: float
    computer_w: float
    source: str = ""

    def __post_init__(self) -> None:
        for name in ("motor_efficiency", "gear_efficiency"):
            value = getattr(self, name)
            if not 0 < value <= 1:
                raise ValueError(f"{name} must be in (0, 1], got {value!r}")
        for name in ("motor_no_load_w", "hotel_w", "measurement_time_s", "measurement_w", "computer_w"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if not (math.isfinite(self.computer_flop_per_s) and self.computer_flop_per_s > 0):
            raise ValueError(f"computer_flop_per_s must be > 0, got {self.computer_flop_per_s!r}")

    @property
    def drive_efficiency(self) -> float:
        """Battery to wheel: motor times gearhead."""
        return self.motor_efficiency * self.gear_efficiency

    def drive_w(self, mechanical_w: float, turning_motors: int) -> float:
        """Battery power of the drive for ``mechanical_w`` (W, >= 0) delivered with
        ``turning_motors`` drive motors turning."""
        return mechanical_w / self.drive_efficiency + self.motor_no_load_w * turning_motors

    @property
    def measurement_j(self) -> float:
        """Battery energy of one measurement, the hotel load meanwhile included, J."""
        return (self.measurement_w + self.hotel_w) * self.measurement_time_s

    def compute_s(self, flop: float) -> float:
        """Time the reference computer takes for ``flop`` floating-point operations, s."""
        return flop / self.computer_flop_per_s

    def as_dict(self) -> dict[str, object]:
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


@dataclass(frozen=True)
class Budget:
    """What a run may spend; None: no budget of that kind.

    Attributes:
        energy_j: battery energy, every term of `ENERGY_TERMS` counted, J.
        time_s: mission time, every term of `TIME_TERMS` counted, s.
        distance_m: distance driven (physics: the chassis's path; grid: the grid
            distance between samples), metres.
    """

    energy_j: float | None = None
    time_s: float | None = None
    distance_m: float | None = None

    def __post_init__(self) -> None:
        for kind, value in self.items():
            if value is not None and not (math.isfinite(value) and value > 0):
                raise ValueError(f"the {kind} budget must be a finite number > 0, got {value!r}")

    def items(self) -> list[tuple[str, float | None]]:
        """(kind, limit) for each of `BUDGET_KINDS`."""
        return [("energy", self.energy_j), ("time", self.time_s), ("distance", self.distance_m)]

    @property
    def any(self) -> bool:
        return any(value is not None for _, value in self.items())

    def as_dict(self) -> dict[str, float | None]:
        return {BUDGET_KEYS[kind][0]: limit for kind, limit in self.items()}


@dataclass(frozen=True)
class LegLimits:
    """What one leg may spend before the mover stops it where it is; None: no limit.

    Attributes:
        energy_j: battery energy of the leg (drive and hotel load while driving), J.
        time_s: driving time of the leg, s.
        distance_m: distance driven on the leg, metres.
    """

    energy_j: float | None = None
    time_s: float | None = None
    distance_m: float | None = None


@dataclass
class EnergyLedger:
    """The books of one run: the totals so far, the distance driven per sample, and what
    is left. ``power`` is None in grid mode, where only distance is counted.
    """

    budget: Budget
    power: PowerModel | None
    #: Time the mover may take to brake to rest after it stopped a leg short, s (held back).
    brake_reserve_s: float = 0.0
    #: (n,) cumulative distance driven up to each sample, metres.
    distance_m: list[float] = field(default_factory=list)
    _totals: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._totals = {k: 0.0 for k in (*ENERGY_TERMS, *TIME_TERMS, "distance_m")}

    @property
    def energy_j(self) -> float:
        return sum(self._totals[k] for k in ENERGY_TERMS)

    @property
    def time_s(self) -> float:
        return sum(self._totals[k] for k in TIME_TERMS)

    @property
    def driven_m(self) -> float:
        return self._totals["distance_m"]

    def left(self) -> dict[str, float | None]:
        """What is left of each budget: {"energy_j", "time_s", "distance_m"} (None: no budget)."""
        spent = {"energy_j": self.energy_j, "time_s": self.time_s, "distance_m": self.driven_m}
        return {
            key: None if limit is None else limit - spent[key] for key, limit in self.budget.as_dict().items()
        }

    def _reserve(self) -> dict[str, float]:
        """What a leg must leave of each budget: one measurement and braking to rest."""
        power = self.power
        if power is None:
            return {"energy_j": 0.0, "time_s": 0.0, "distance_m": 0.0}
        return {
            "energy_j": power.measurement_j + power.hotel_w * self.brake_reserve_s,
            "time_s": power.measurement_time_s + self.brake_reserve_s,
            "distance_m": 0.0,
        }

    def spent(self) -> str | None:
        """The first budget (in `BUDGET_KINDS` order) with too little left for another
        leg and measurement, or None."""
        left, reserve = self.left(), self._reserve()
        for kind in BUDGET_KINDS:
            key = BUDGET_KEYS[kind][0]
            if left[key] is not None and left[key] <= reserve[key] + 1e-9:
                return kind
        return None

    def leg_limits(self) -> LegLimits:
        """What the next leg may spend: what is left, less one measurement and braking to rest."""
        left, reserve = self.left(), self._reserve()
        return LegLimits(
            **{key: None if value is None else value - reserve[key] for key, value in left.items()}
        )

    def add_sample(
        self,
        *,
        distance_m: float,
        drive_j: float = 0.0,
        drive_s: float = 0.0,
        fit_flop: float = 0.0,
        recovery_s: float = 0.0,
    ) -> dict[str, float]:
        """Book one sample: its leg (``drive_j`` is the battery's drive energy, the hotel
        load not included), the recovery of a failed leg (``recovery_s`` of mission time,
        the hotel load over it in ``recovery_j``), its measurement, and the learner's
        ``fit_flop`` after it. Returns this sample's own terms."""
        own = {k: 0.0 for k in (*ENERGY_TERMS, *TIME_TERMS)}
        power = self.power
        if power is not None:
            compute_s = power.compute_s(fit_flop)
            own.update(
                drive_s=drive_s,
                measurement_s=power.measurement_time_s,
                compute_s=compute_s,
                drive_j=drive_j,
                hotel_j=power.hotel_w * (drive_s + power.measurement_time_s + compute_s),
                measurement_j=power.measurement_w * power.measurement_time_s,
                compute_j=power.computer_w * compute_s,
                recovery_s=recovery_s,
                recovery_j=power.hotel_w * recovery_s,
            )
        for key, value in own.items():
            self._totals[key] += value
        self._totals["distance_m"] += distance_m
        self.distance_m.append(self._totals["distance_m"])
        return own
