"""Paired inference over a campaign's trials: what ``paired.md`` tests, and how.

Trials are paired by terrain realisation and start seed: two strategies run with the same
model on the same realisation of a terrain (a crater drawn from the same generator seed)
from the same start. A campaign may group several realisations of one terrain (its terrain
entries' ``group``), so that a test covers starts and terrains alike.

The test is an exact two-sided sign-flip (permutation) test of the mean paired difference
(`sign_flip_p`). With n pairs whose differences are not zero its smallest attainable p is
2 / 2^n (`smallest_sign_flip_p`): 0.25 for 3 pairs, 0.0625 for 5, 0.03125 for 6. A
comparison whose pairs cannot reach p < `ALPHA` is *descriptive*: its mean difference is
shown and no p-value is claimed.

The campaign file names its primary comparisons (`PrimaryComparison`); those alone form
the family whose p-values Holm's step-down procedure adjusts (`holm_adjusted`; Holm 1979,
Scand. J. Statist. 6, 65-70), so that the chance of any false positive among them is at most
`ALPHA`. Every other test in ``paired.md`` is exploratory: its raw p is shown, and no
correction is claimed for it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

__all__ = [
    "ALPHA",
    "PAIRED_METRICS",
    "PairedMetric",
    "PrimaryComparison",
    "holm_adjusted",
    "sign_flip_p",
    "smallest_sign_flip_p",
]

#: The family-wise error rate of the primary comparisons, and the level below which a
#: comparison must be able to reach to be tested at all.
ALPHA = 0.05


def sign_flip_p(differences: Sequence[float | None]) -> float:
    """Exact two-sided p-value of a paired sign-flip (permutation) test that the mean of
    ``differences`` is zero: the share of the 2^n sign patterns whose mean is at least as
    far from zero (Fisher's randomisation test; n up to 20, else 100,000 random patterns
    from a fixed seed). NaN when there is no difference to test."""
    values = np.asarray([d for d in differences if d is not None and math.isfinite(d)], dtype=np.float64)
    n = len(values)
    if n == 0:
        return math.nan
    observed = abs(values.mean())
    if n <= 20:
        patterns = ((np.arange(2**n)[:, None] >> np.arange(n)) & 1) * 2 - 1
    else:
        patterns = np.random.default_rng(0).choice([-1, 1], size=(100_000, n))
    means = np.abs((patterns * values).mean(axis=1))
    return float(np.mean(means >= observed - 1e-12))


def smallest_sign_flip_p(differences: Sequence[float | None]) -> float:
    """The smallest p-value `sign_flip_p` can give for pairs like these, whatever their sizes.

    Only the all-plus and the all-minus patterns are as extreme as the most extreme data,
    and flipping a zero difference changes nothing, so with k differences that are not zero
    it is 2 / 2^k (1 with none): 0.25 for 3, 0.0625 for 5, 0.03125 for 6. Past 20 pairs the
    test samples its patterns and can reach any p.
    """
    nonzero = sum(1 for d in differences if d is not None and math.isfinite(d) and d != 0.0)
    if nonzero == 0:
        return 1.0
    return 0.0 if nonzero > 20 else 2.0 / 2.0**nonzero


def holm_adjusted(p_values: Sequence[float]) -> list[float]:
    """Holm's step-down adjusted p-values (Holm 1979), in the order given.

    With the m p-values sorted, p_(1) <= ... <= p_(m), the adjusted p_(i) is
    max over j <= i of min(1, (m - j + 1) p_(j)); rejecting where it is below alpha controls
    the family-wise error rate at alpha under any dependence between the tests. A NaN
    p-value (a comparison that could not be tested) counts as 1: it stays in the family.
    """
    values = [1.0 if p is None or not math.isfinite(p) else float(p) for p in p_values]
    m = len(values)
    order = sorted(range(m), key=lambda i: values[i])
    adjusted = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * values[i]))
        adjusted[i] = running
    return adjusted


@dataclass(frozen=True)
class PairedMetric:
    """A metric that ``paired.md`` compares: its key in campaign files, its column title
    (with its unit), and how it is read from a trial's metrics.json (None: unknown)."""

    key: str
    title: str
    read: Callable[[Mapping[str, Any]], float | None]


def _final_rms(document: Mapping[str, Any]) -> float | None:
    return ([e for e in document["rms"] if e is not None] or [None])[-1]


def _mean_rms_over_budget(document: Mapping[str, Any]) -> float | None:
    return (document.get("rms_over_budget") or {}).get("mean_rms")


PAIRED_METRICS: tuple[PairedMetric, ...] = (
    PairedMetric("final_rms", "final RMS (field units)", _final_rms),
    PairedMetric("mean_rms_over_budget", "mean RMS over the budget (field units)", _mean_rms_over_budget),
    PairedMetric(
        "battery_kj",
        "battery (kJ)",
        lambda d: d["battery_energy_j"] / 1000 if d.get("battery_energy_j") is not None else None,
    ),
    PairedMetric(
        "failed_legs",
        "failed legs (count)",
        lambda d: sum(d["failed_legs"].values()) if "failed_legs" in d else None,
    ),
)


@dataclass(frozen=True)
class PrimaryComparison:
    """A comparison that a campaign names as primary: strategy ``a`` against ``b`` (their
    campaign labels) on ``metric`` (a key of `PAIRED_METRICS`), tested in each terrain group
    of ``terrains`` and each model of ``models`` (empty: all of the campaign's).

    Attributes:
        direction: "less" or "greater": what the campaign expects of A's mean against B's
            (the test stays two-sided; the direction says which side counts as kept).
        target_ratio: the ratio mean(A) / mean(B) the campaign expects A to reach (at most
            it with "less", at least it with "greater"); None: none.
    """

    a: str
    b: str
    metric: str
    terrains: tuple[str, ...] = ()
    models: tuple[str, ...] = ()
    direction: Literal["less", "greater"] | None = None
    target_ratio: float | None = None

    @property
    def name(self) -> str:
        return f"{self.a} vs {self.b}: {self.metric}"

    def as_dict(self) -> dict[str, Any]:
        """The comparison as campaign.json keeps it (`from_dict` reads it back)."""
        return {
            "a": self.a,
            "b": self.b,
            "metric": self.metric,
            "terrains": list(self.terrains),
            "models": list(self.models),
            "direction": self.direction,
            "target_ratio": self.target_ratio,
        }

    @classmethod
    def from_dict(cls, entry: Mapping[str, Any]) -> PrimaryComparison:
        return cls(
            a=str(entry["a"]),
            b=str(entry["b"]),
            metric=str(entry["metric"]),
            terrains=tuple(entry.get("terrains") or ()),
            models=tuple(entry.get("models") or ()),
            direction=entry.get("direction"),
            target_ratio=entry.get("target_ratio"),
        )

    def verdict(self, mean_a: float, mean_b: float, adjusted_p: float) -> str:
        """The comparison's verdict: "kept" when A's mean lies on the expected side of B's
        (and within the target ratio) with a Holm-adjusted p below `ALPHA`, else "missed";
        "no target" when the campaign named no direction."""
        if self.direction is None:
            return "no target"
        side = mean_a < mean_b if self.direction == "less" else mean_a > mean_b
        ratio_ok = True
        if self.target_ratio is not None:
            if mean_b == 0:
                ratio_ok = False
            else:
                ratio = mean_a / mean_b
                ratio_ok = (
                    ratio <= self.target_ratio if self.direction == "less" else ratio >= self.target_ratio
                )
        return "kept" if side and ratio_ok and adjusted_p < ALPHA else "missed"
