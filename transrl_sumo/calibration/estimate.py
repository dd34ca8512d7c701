"""From readings to CTM parameters: free-flow speeds and movement capacities.

Rules (every value is the mean over the seeds of the per-seed value):

- **free-flow speed** of a link: its length / the mean time light-demand vehicles spent on
  it (:func:`~transrl_sumo.calibration.simulate.run_light`), within the bounds scenario.toml
  allows and **no lower than 2 Q / kj** (Q, kj: the link's capacity and jam density in the CTM),
  the speed at which the backward wave is as fast as the forward one (w = v, critical density
  half the jam density, Daganzo's CTM's assumption). A lower light-demand speed is time spent
  waiting at a red light or a yield line on a short link (e.g. 12.6 m crossed in 12.7 s on
  average on the RESCO cologne8 network): a link's diagram cannot hold it (at v < Q / kj the
  critical density would exceed the jam density), so it is floored and the measured value kept
  as a comment; the waiting is not modelled (the junction's green share still limits its
  movements' capacities). A link no vehicle crossed keeps its default.
- **movement capacity** (veh/h, all lanes): the probe's discharge at the stop line, written
  only if the movement is **saturated**: it discharged at most ``1 -``
  :data:`SATURATION_MARGIN` of what its link i delivers with nothing downstream (i's
  reference probe), so the junction, not the supply, set the flow. A movement that passed
  (about) whatever i delivers is no bottleneck of its own; its flow is kept as a lower bound
  in the file's comments but constrains nothing.
- **merge weight** of a minor movement (i', j) (:class:`~transrl_sumo.calibration.probes.
  MergeProbe`): with the major movement (i, j) saturated and the minor fed at a rate, the CTM's
  weighted supply ``q_major + w q_minor = R_j`` (R_j: the CTM's capacity of j, its discharge
  capacity if it has one) is fitted by least squares over the probe's rates and seeds,
  ``w = sum q_minor (R_j - q_major) / sum q_minor^2``. Written when it is above 1 +
  :data:`WEIGHT_MARGIN` (the merging stream costs the merge more than its own vehicles) and
  the fit applies: the major movement alone discharged at least R_j (1 - SATURATION_MARGIN)
  in SUMO (so R_j is what limits it) and the minor passed at least
  :data:`MIN_MINOR_SHARE` of its rate (a minor road that yields to a saturated major passes
  nearly nothing: a matter of priority, which a weight does not express). Bounded by the
  scenario format's weight bounds.
- **no link capacity**: one would be written only for a link with no movement capacity
  written, and the probes measure limits per movement only, so none is written (scenario.toml's
  or the default capacity stays). Where the junction limits a link's movements, their turn
  capacities express the limit at the node (queue at the stop line, the link's FIFO kept); a
  link capacity there (the rule before: the largest discharge of its movements / its lanes)
  capped every cell of the link and moved the queue upstream in the CTM.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from transrl_sumo.calibration.simulate import MergeReading, ProbeReading
from transrl_sumo.scenario.load import (
    MAX_MERGE_WEIGHT,
    MAX_SPEED_M_S,
    MIN_MERGE_WEIGHT,
    MIN_SPEED_M_S,
)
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


#: A merge weight is written when it exceeds 1 by more than this.
WEIGHT_MARGIN = 0.05
#: A merge probe's minor stream must pass at least this share of its rate for a weight fit.
MIN_MINOR_SHARE = 0.1


@dataclass(frozen=True)
class MergeEstimate:
    """A minor movement's merge weight over its probes (module docstring).

    Attributes:
        weight: the fitted w, rounded to 0.01 and within the format's bounds (None: the fit
            does not apply, see ``reason``).
        reason: why it is not written into calibration.toml ("" if it is).
        points: (rate, minor veh/h, major veh/h) per probe, means over seeds.
        supply: R_j, veh/h, the CTM's capacity of the outgoing link the fit uses.
        major_alone: veh/h, the major movement's discharge alone (its movement probe).
    """

    weight: float | None
    reason: str
    points: tuple[tuple[float, float, float], ...]
    supply: float
    major_alone: float

    @property
    def written(self) -> bool:
        """Whether it goes into calibration.toml."""
        return not self.reason


def merge_estimate(readings: Mapping[float, Sequence[MergeReading]], supply: float,
                   major_alone: float) -> MergeEstimate:
    """The merge weight from the probes' ``readings`` (rate veh/h -> one reading per seed),
    the CTM's capacity ``supply`` (veh/h) of the outgoing link and the major movement's
    discharge alone (veh/h)."""
    points = []
    num = den = 0.0
    passes = True
    for rate in sorted(readings):
        for reading in readings[rate]:
            minor, major = reading.minor.flow, reading.major.flow
            num += minor * (supply - major)
            den += minor * minor
        minor = statistics.fmean(r.minor.flow for r in readings[rate])
        major = statistics.fmean(r.major.flow for r in readings[rate])
        points.append((rate, round(minor, 1), round(major, 1)))
        passes = passes and minor >= MIN_MINOR_SHARE * rate
    weight = None
    if not passes or den <= 0.0:
        reason = "the minor stream passed almost nothing beside the saturated major (priority)"
    elif major_alone < (1.0 - SATURATION_MARGIN) * supply:
        reason = (f"the major movement alone passed {major_alone:g} veh/h, below the "
                  f"outgoing link's {supply:g}: the link's capacity does not bind it")
    else:
        weight = round(num / den, 2)
        reason = ("" if weight > 1.0 + WEIGHT_MARGIN else
                  "at most 1: the merge costs no more than the minor stream's own vehicles")
        weight = min(max(weight, MIN_MERGE_WEIGHT), MAX_MERGE_WEIGHT)
    return MergeEstimate(weight=weight, reason=reason, points=tuple(points),
                         supply=round(supply, 1), major_alone=major_alone)


@dataclass(frozen=True)
class LinkEstimate:
    """Calibrated values of one link; None: not measured (the default stays).

    Attributes:
        free_flow_speed: m/s. travel_time: s, the mean time on it.
        measured_speed: m/s, length / travel_time before the floor; None if not floored.
    """

    free_flow_speed: float | None
    travel_time: float | None
    measured_speed: float | None = None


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
    """m/s: ``length`` over the mean of the per-seed mean times (s), within the scenario
    format's bounds; None without any."""
    means = [statistics.fmean(ts) for ts in travel_times if ts]
    if not means or statistics.fmean(means) <= 0:
        return None
    speed = length / statistics.fmean(means)
    return round(min(max(speed, MIN_SPEED_M_S), MAX_SPEED_M_S), 2)


def link_estimates(network: RoadNetwork, used: Sequence[str],
                   travel_times: Mapping[str, Sequence[Sequence[float]]],
                   floors: Mapping[str, float]) -> dict[str, LinkEstimate]:
    """Per used link, its free-flow speed and mean travel time (module docstring; no link
    capacity); ``floors``: per link the lowest speed its diagram allows, 2 Q / kj, m/s."""
    out = {}
    for link in used:
        times = travel_times.get(link, ())
        means = [statistics.fmean(ts) for ts in times if ts]
        speed = free_flow_speed(network.edges[link].length, times)
        floor = math.ceil(floors[link] * 100.0) / 100.0  # rounded up as the file rounds
        floored = speed is not None and speed < floor
        out[link] = LinkEstimate(
            free_flow_speed=floor if floored else speed,
            travel_time=round(statistics.fmean(means), 2) if means else None,
            measured_speed=speed if floored else None)
    return out
