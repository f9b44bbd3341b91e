"""Paired comparisons of two rules on the same test seeds (issue G's statistics, first part).

When two rules run on the same seeds, their successes are paired: per seed, (rule, fixed) is one
of (1, 1), (1, 0), (0, 1), (0, 0), counted ``a, b, c, d``. The difference of success rates is
``(b − c) / n`` and only the discordant seeds (``b + c``) carry information about it, so a paired
interval is much narrower than one that treats the two cells as independent (Newcombe's
unpaired interval in :mod:`sahorizon.evaluation.report`) when the rules mostly agree.

- :func:`paired_interval`: Newcombe (1998, "Improved confidence intervals for the difference
  between binomial proportions based on paired data", method 10): the two marginal Wilson
  intervals combined with the phi correlation of the 2×2 table. Written here: no library we
  depend on offers it.
- :func:`mcnemar_exact`: McNemar's exact test, the two-sided binomial test of ``b`` against
  ``b + c`` trials at ½ (scipy's ``binomtest``).
- :func:`episodes_for_half_width`: how many paired episodes give a wanted half-width, from a
  pilot's discordance rate (normal approximation of the paired difference's variance).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from scipy.stats import binomtest

from sahorizon.evaluation.evaluate import wilson_interval

Z95 = 1.959963984540054


@dataclass(frozen=True)
class PairedCounts:
    """Seeds where both succeeded (``a``), only the first rule (``b``), only the second (``c``), neither (``d``)."""

    a: int
    b: int
    c: int
    d: int

    def __post_init__(self) -> None:
        if min(self.a, self.b, self.c, self.d) < 0:
            raise ValueError(f"paired counts must be non-negative, got {self}")

    @property
    def n(self) -> int:
        return self.a + self.b + self.c + self.d

    @property
    def difference(self) -> float:
        """Success rate of the first rule minus the second's, on the shared seeds."""
        return (self.b - self.c) / self.n if self.n else float("nan")

    @property
    def discordance(self) -> float:
        """Share of seeds on which the two rules disagree, ``(b + c) / n``."""
        return (self.b + self.c) / self.n if self.n else float("nan")


def pair(first: Mapping[int, bool], second: Mapping[int, bool]) -> PairedCounts:
    """Counts over the seeds both ``{seed: success}`` maps hold; seeds of one only are left out."""
    seeds = first.keys() & second.keys()
    a = sum(first[s] and second[s] for s in seeds)
    b = sum(first[s] and not second[s] for s in seeds)
    c = sum(second[s] and not first[s] for s in seeds)
    return PairedCounts(a, b, c, len(seeds) - a - b - c)


def paired_interval(counts: PairedCounts, z: float = Z95) -> tuple[float, float]:
    """95 % interval (by default) of ``counts.difference`` (Newcombe 1998, method 10)."""
    n = counts.n
    if n == 0:
        return (float("nan"), float("nan"))
    a, b, c, d = counts.a, counts.b, counts.c, counts.d
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson_interval(a + b, n, z)
    l2, u2 = wilson_interval(a + c, n, z)
    denom = (a + b) * (c + d) * (a + c) * (b + d)
    phi = (a * d - b * c) / math.sqrt(denom) if denom > 0 else 0.0
    diff = p1 - p2
    dl1, du1, dl2, du2 = p1 - l1, u1 - p1, p2 - l2, u2 - p2
    lower = diff - math.sqrt(max(0.0, dl1**2 - 2 * phi * dl1 * du2 + du2**2))
    upper = diff + math.sqrt(max(0.0, du1**2 - 2 * phi * du1 * dl2 + dl2**2))
    return (max(-1.0, lower), min(1.0, upper))


def mcnemar_exact(counts: PairedCounts) -> float:
    """Two-sided exact McNemar p-value: are ``b`` and ``c`` unequal beyond chance? (1.0 with no discordance)."""
    discordant = counts.b + counts.c
    if discordant == 0:
        return 1.0
    return float(binomtest(counts.b, discordant, 0.5).pvalue)


def episodes_for_half_width(discordance: float, half_width: float, difference: float = 0.0, z: float = Z95) -> int:
    """Paired episodes for a 95 % half-width of ``half_width`` on the difference, from a pilot's
    ``discordance`` rate and difference: ``n = z² (q − Δ²) / h²`` (the variance of a paired
    difference of proportions is ``(q − Δ²) / n``)."""
    if not 0 <= discordance <= 1 or half_width <= 0 or abs(difference) > discordance:
        raise ValueError(f"need 0 <= |difference| <= discordance <= 1 and half_width > 0, got "
                         f"{difference}, {discordance}, {half_width}")
    return max(1, math.ceil(z * z * (discordance - difference**2) / half_width**2))
