"""Triangular fundamental diagram per link, defaults per road type, and model mismatch.

A link with free-flow speed v (m/s), capacity Q (veh/s, all lanes) and jam density kj (veh/m,
all lanes) has critical density kc = Q / v and backward wave speed w = Q / (kj - kc) (m/s).

Per-lane capacity and jam density come from the scenario's ``[links.ID]`` table when given,
else from :data:`ROAD_TYPE_DEFAULTS`, chosen by the link's speed limit. The defaults were
calibrated against SUMO 1.28's default car (Krauss, tau 1 s, sigma 0.5, length 5 m, minGap
2.5 m) with ``benchmarks/calibrate_ctm.py`` (3 seeds): the queue discharge flow of the lane
downstream of a 2->1 zipper lane drop with a standing queue (the bottleneck type of the bundled
networks), and 1 / (length + minGap) for the jam density.

Slow streets: the road type's capacity is capped by Newell's car-following capacity at the
link's default free-flow speed, ``v / (v tau + 1 / kj)`` per lane (:func:`newell_capacity`,
tau = :data:`REACTION_TIME_S`, SUMO's default), which binds only below about 6 m/s (e.g. a
10 km/h living street: 767 veh/h/lane, not 1550): without it a slow link's critical density
Q / v would exceed its jam density and its diagram would not exist. A ``capacity`` given in
the scenario is taken as it is.

Free-flow speed: SUMO's drivers dawdle (Krauss sigma), which costs an almost constant
:data:`DAWDLE_SPEED_LOSS` below the speed limit (measured: travel times 4 % above length / limit
at 30 m/s, 9 % at 10 m/s), so the model's free-flow speed is ``limit - DAWDLE_SPEED_LOSS`` unless
the scenario gives ``free_flow_speed``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class RoadTypeDefaults:
    """Per-lane parameters of a road type.

    Attributes:
        min_speed: lowest speed limit (m/s) of the type.
        capacity: veh/h/lane (SUMO queue discharge).
        jam_density: veh/km/lane.
    """

    name: str
    min_speed: float
    capacity: float
    jam_density: float


#: Road types by speed limit, fastest first (see module docstring for the calibration).
ROAD_TYPE_DEFAULTS: tuple[RoadTypeDefaults, ...] = (
    RoadTypeDefaults("motorway", 25.0, 1760.0, 133.3),
    RoadTypeDefaults("arterial", 15.0, 1710.0, 133.3),
    RoadTypeDefaults("local", 0.0, 1550.0, 133.3),
)

#: s, the drivers' reaction time of Newell's capacity (SUMO's default ``tau``).
REACTION_TIME_S = 1.0

#: m/s lost to Krauss dawdling at free flow (fits 10-30 m/s speed limits to about 1 %).
DAWDLE_SPEED_LOSS = 0.75


def newell_capacity(speed: float, jam_density: float,
                    reaction_time: float = REACTION_TIME_S) -> float:
    """veh/h/lane at which vehicles at ``speed`` m/s keep their reaction time's distance
    (``reaction_time`` s) plus the jam spacing (``jam_density`` veh/km/lane): Newell's
    triangular diagram's capacity."""
    return 3600.0 * speed / (speed * reaction_time + 1000.0 / jam_density)


def road_type(speed: float) -> RoadTypeDefaults:
    """The road type of a link with speed limit ``speed`` (m/s)."""
    for defaults in ROAD_TYPE_DEFAULTS:
        if speed >= defaults.min_speed:
            return defaults
    return ROAD_TYPE_DEFAULTS[-1]


@dataclass(frozen=True)
class LinkFD:
    """Triangular fundamental diagram of one link (all lanes).

    Attributes:
        v: free-flow speed, m/s.
        capacity: veh/s.
        jam_density: veh/m.
        discharge: veh/s admitted while the upstream cell is congested (capacity drop);
            None = no drop.
    """

    v: float
    capacity: float
    jam_density: float
    discharge: float | None = None

    @property
    def critical_density(self) -> float:
        """veh/m."""
        return self.capacity / self.v

    @property
    def w(self) -> float:
        """Backward wave speed, m/s (positive number; waves travel upstream)."""
        return self.capacity / (self.jam_density - self.critical_density)


def mismatch_factors(n_links: int, low: float, high: float, seed: int) -> np.ndarray:
    """Multiplicative factors ``1 + s * u``, u ~ U[low, high], s = +-1 with equal chance.

    Shape (n_links, 2): column 0 scales free-flow speed, column 1 capacity. Drawn from
    ``numpy.random.default_rng(seed)``; the paper's corridor setting is low=0.10, high=0.20.
    """
    if not 0 <= low <= high < 1:
        raise ValueError(f"mismatch range must satisfy 0 <= low <= high < 1, got {low}:{high}")
    rng = np.random.default_rng(seed)
    magnitude = rng.uniform(low, high, size=(n_links, 2))
    sign = rng.choice(np.array([-1.0, 1.0]), size=(n_links, 2))
    return 1.0 + sign * magnitude
