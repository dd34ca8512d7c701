"""Path ratios: the invertible action map and the rounding of ratios to vehicles.

**Stick-breaking map.** For an OD with k paths, the action holds k-1 numbers a in [0, 1]:
``r_1 = a_1``, ``r_i = a_i * prod_{j<i} (1 - a_j)``, ``r_k = prod_{j<k} (1 - a_j)``.
Every ratio vector on the simplex has exactly one preimage once a convention is fixed for the
degenerate case: when the remaining mass ``1 - sum_{j<i} r_j`` is 0, ``a_i`` does not matter and
the inverse returns 0.5 (the centre of the range). A one-path OD takes no action entries.

**Largest remainder.** ``n`` vehicles are split as ``floor(n r_p)`` plus one extra vehicle for
the paths with the largest remainders (ties: lower path index), so realised counts follow the
ratios to within one vehicle. **Interleaving** then orders them over the interval: vehicle i
takes the path p (with vehicles left) that is furthest behind its share, i.e. maximises
``c_p (i+1)/n - assigned_p`` (ties: lower index), so paths are mixed evenly in time.

**Sequential split** (en-route guidance, where the number of vehicles of an interval is not
known in advance): vehicle m (1-based) takes the path furthest below the largest-remainder
split of m vehicles (ties: the largest lag ``m r_p - assigned_p``, then the lower index). After
every vehicle the counts *are* the largest-remainder split of the vehicles so far: always with
two paths (that split never takes a vehicle away as m grows), with more paths except where it
does (the Alabama paradox of largest remainder: about 5 % of the vehicles of random splits
over 2-6 paths); then within about one vehicle of ``m r_p`` (measured on those splits: at
most 0.92 vehicles with up to 4 paths, 1.05 with 6).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from transrl_sumo.scenario.model import ODPair

#: Value returned by the inverse map where the stick is already used up.
DEGENERATE_STICK = 0.5


def sticks_to_ratios(sticks: np.ndarray) -> np.ndarray:
    """Map k-1 stick fractions in [0, 1] to k path ratios summing to 1."""
    sticks = np.clip(np.asarray(sticks, dtype=float), 0.0, 1.0)
    remaining = np.concatenate(([1.0], np.cumprod(1.0 - sticks)))
    return np.concatenate((sticks * remaining[:-1], remaining[-1:]))


def ratios_to_sticks(ratios: np.ndarray) -> np.ndarray:
    """Inverse of :func:`sticks_to_ratios` (ratios are clipped at 0 and renormalised)."""
    ratios = np.maximum(np.asarray(ratios, dtype=float), 0.0)
    total = ratios.sum()
    if not np.isfinite(total) or total <= 0:
        raise ValueError(f"path ratios must be finite, >= 0 and not all 0, got {ratios}")
    ratios = ratios / total
    remaining = (1.0 - np.concatenate(([0.0], np.cumsum(ratios))))[: len(ratios) - 1]
    sticks = np.full(len(ratios) - 1, DEGENERATE_STICK)
    alive = remaining > 1e-12
    sticks[alive] = np.clip(ratios[:-1][alive] / remaining[alive], 0.0, 1.0)
    return sticks


@dataclass(frozen=True)
class ActionMap:
    """Concatenated stick-breaking actions of the controlled ODs, in scenario order."""

    ods: tuple[ODPair, ...]

    @property
    def size(self) -> int:
        """Length of the action vector: sum of (paths - 1) over controlled ODs."""
        return sum(od.n_paths - 1 for od in self.ods)

    def _slices(self) -> list[slice]:
        bounds = np.cumsum([0] + [od.n_paths - 1 for od in self.ods])
        return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

    def to_ratios(self, action: np.ndarray) -> list[np.ndarray]:
        """Path ratios per controlled OD; values outside [0, 1] are clipped.

        Raises:
            ValueError: on a wrong shape or a NaN/inf entry.
        """
        action = np.asarray(action, dtype=float).reshape(-1)
        if action.shape != (self.size,):
            raise ValueError(f"action must have {self.size} entries, got {action.shape[0]}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"action contains NaN or inf: {action}")
        return [sticks_to_ratios(action[s]) for s in self._slices()]

    def to_action(self, ratios: list[np.ndarray]) -> np.ndarray:
        """Action vector (float32) whose :meth:`to_ratios` gives back ``ratios``."""
        if len(ratios) != len(self.ods):
            raise ValueError(f"expected ratios for {len(self.ods)} controlled ODs")
        parts = []
        for od, r in zip(self.ods, ratios, strict=True):
            if len(r) != od.n_paths:
                raise ValueError(f"OD {od.id!r} has {od.n_paths} paths, got {len(r)} ratios")
            parts.append(ratios_to_sticks(r))
        return np.concatenate(parts).astype(np.float32) if parts else np.zeros(0, np.float32)


def largest_remainder(n: int, ratios: np.ndarray) -> np.ndarray:
    """Split ``n`` vehicles over paths in proportion to ``ratios`` (exact total ``n``)."""
    ratios = np.asarray(ratios, dtype=float)
    quotas = n * ratios / ratios.sum()
    counts = np.floor(quotas + 1e-9).astype(np.int64)
    short = n - int(counts.sum())
    if short > 0:
        order = np.lexsort((np.arange(len(ratios)), -(quotas - counts)))
        counts[order[:short]] += 1
    return counts


def interleave(counts: np.ndarray) -> np.ndarray:
    """Order path indices so each path's vehicles are spread evenly over the sequence."""
    counts = np.asarray(counts, dtype=np.int64)
    n = int(counts.sum())
    assigned = np.zeros_like(counts)
    order = np.empty(n, dtype=np.int64)
    for i in range(n):
        lag = counts * (i + 1) / n - assigned
        lag[assigned >= counts] = -np.inf
        p = int(np.argmax(lag))
        order[i] = p
        assigned[p] += 1
    return order


def next_path(assigned: Sequence[int], ratios: Sequence[float],
              total: float | None = None) -> int:
    """Path of the next vehicle of a sequential split (module docstring), given the vehicles
    ``assigned`` so far per path and the ratios (>= 0, not all 0; ``total``: their numpy sum,
    computed if not given). Plain Python (called once per guided vehicle, a few paths): the
    same floating-point steps as :func:`largest_remainder`, so the same split."""
    if total is None:
        total = float(np.sum(np.asarray(ratios, dtype=float)))
    m = sum(assigned) + 1
    quotas = [m * r / total for r in ratios]
    counts = [math.floor(q + 1e-9) for q in quotas]
    short = m - sum(counts)
    if short > 0:  # largest remainders first, ties: lower index
        for p in sorted(range(len(quotas)), key=lambda p: (counts[p] - quotas[p], p))[:short]:
            counts[p] += 1
    return max(range(len(quotas)),
               key=lambda p: (counts[p] - assigned[p], quotas[p] - assigned[p], -p))
