"""From readings to CTM parameters: free-flow speeds, movement and link capacities.

Rules (every value is the mean over the seeds of the per-seed value):

- **free-flow speed** of a link: its length / the mean time light-demand vehicles spent on
  it (:func:`~transrl_sumo.calibration.simulate.run_light`), within the bounds scenario.toml
  allows; a link no vehicle crossed keeps its default.
- **movement capacity** (veh/h, all lanes): the probe's discharge at the stop line, written
  only if the movement is **saturated**: it discharged at most ``1 -``
  :data:`SATURATION_MARGIN` of what its link i delivers with nothing downstream (i's
  reference probe), so the junction, not the supply, set the flow. A movement that passed
  (about) whatever i delivers is no bottleneck of its own; its flow is kept as a lower bound
  in the file's comments but constrains nothing.
- **link capacity** (veh/h/lane, scenario.toml's unit): the largest discharge of the link's
  movements / its lanes, when every movement of the link on the scenario's paths was
  saturated (else the link passes more than some probe could push through it, and the
  default stays).
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from transrl_sumo.calibration.simulate import ProbeReading
from transrl_sumo.scenario.load import MAX_CAPACITY_VEH_H_LANE, MAX_SPEED_M_S, MIN_SPEED_M_S
from transrl_sumo.scenario.model import RoadNetwork

#: A movement is saturated when it discharges at most 1 - this share of its link's reference
#: flow (per-seed flows over a 360 s window differ by up to ~3 %; measured: unqueued
#: movements within 1 % of the reference, a yielding turn 12 % below it, signals 45-80 %).
SATURATION_MARGIN = 0.05


@dataclass(frozen=True)
class MovementEstimate:
    """A movement's discharge over the seeds.

    Attributes:
        flow: veh/h, mean over seeds; per_seed: veh/h per seed.
        reference: veh/h, what the movement's link delivered with nothing downstream.
        saturated: whether the junction limited it (then ``flow`` is its capacity).
    """

    flow: float
    per_seed: tuple[float, ...]
    reference: float
    saturated: bool


@dataclass(frozen=True)
class LinkEstimate:
    """Calibrated values of one link; None: not measured (the default stays).

    Attributes:
        free_flow_speed: m/s. capacity: veh/h/lane. travel_time: s, the mean time on it.
    """

    free_flow_speed: float | None
    capacity: float | None
    travel_time: float | None


def mean_flow(readings: Sequence[ProbeReading]) -> tuple[float, tuple[float, ...]]:
    """(mean, per seed) of a probe's flow over its seeds, veh/h, rounded to 0.1."""
    flows = tuple(round(r.flow, 1) for r in readings)
    return round(statistics.fmean(flows), 1), flows


def movement_estimate(readings: Sequence[ProbeReading], reference: Sequence[ProbeReading]
                      ) -> MovementEstimate:
    """A movement's discharge from its probe's ``readings`` and its link's ``reference``
    readings (one per seed each)."""
    flow, per_seed = mean_flow(readings)
    delivered, _ = mean_flow(reference)
    return MovementEstimate(flow=flow, per_seed=per_seed, reference=delivered,
                            saturated=flow <= (1.0 - SATURATION_MARGIN) * delivered)


def free_flow_speed(length: float, travel_times: Sequence[Sequence[float]]) -> float | None:
    """m/s: ``length`` over the mean of the per-seed mean times (s); None without any."""
    means = [statistics.fmean(ts) for ts in travel_times if ts]
    if not means or statistics.fmean(means) <= 0:
        return None
    speed = length / statistics.fmean(means)
    return round(min(max(speed, MIN_SPEED_M_S), MAX_SPEED_M_S), 2)


def link_estimates(network: RoadNetwork, used: Sequence[str],
                   movements: Mapping[tuple[str, str], MovementEstimate],
                   travel_times: Mapping[str, Sequence[Sequence[float]]]
                   ) -> dict[str, LinkEstimate]:
    """Per used link, its free-flow speed and capacity (module docstring)."""
    by_link: dict[str, list[MovementEstimate]] = {}
    for (i, _), estimate in movements.items():
        by_link.setdefault(i, []).append(estimate)
    out = {}
    for link in used:
        edge = network.edges[link]
        times = travel_times.get(link, ())
        mine = by_link.get(link, [])
        capacity = None
        if mine and all(m.saturated for m in mine):
            capacity = round(min(max(m.flow for m in mine) / edge.lanes,
                                 MAX_CAPACITY_VEH_H_LANE), 1)
        means = [statistics.fmean(ts) for ts in times if ts]
        out[link] = LinkEstimate(
            free_flow_speed=free_flow_speed(edge.length, times), capacity=capacity,
            travel_time=round(statistics.fmean(means), 2) if means else None)
    return out
