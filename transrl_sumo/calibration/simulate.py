"""Running SUMO for the calibration: one group of movement probes, or the light-demand run.

Both start SUMO through :class:`~transrl_sumo.sumo.session.SumoSession` on a probe scenario
(:func:`~transrl_sumo.calibration.probes.probe_scenario`): the calibrated scenario's built
network, its ``[simulation]`` mode and options, the project's SUMO options (no teleports,
1 s steps) and its vehicles (default car type, ``departLane="best"``, ``departSpeed="max"``).
Readings come from libsumo's per-step lists (vehicles departed and arrived, by id) and edge
getters, in micro and meso alike. libsumo holds one simulation per process: call these in a
process of their own (the calibration's worker pool).
"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from transrl_sumo.calibration.probes import MergeProbe, MovementProbe, probe_scenario
from transrl_sumo.ctm.network import timed_signals
from transrl_sumo.demand import departure_times
from transrl_sumo.scenario.model import RoadNetwork, SimulationSettings
from transrl_sumo.sumo.session import SumoSession

#: m/s: a vehicle slower than this stands still (SUMO's threshold for its waiting time).
STOPPED_SPEED_M_S = 0.1
#: Where a probe's vehicles enter i: behind the last vehicle there (SUMO's ``departPos``).
#: Inserted at the start of i instead, a lane takes at most ~1650 veh/h at 15-30 m/s (SUMO's
#: insertion limit with ``departSpeed="max"``), less than a free lane carries (~2250 at
#: 30 m/s, measured on two-route's e_r1b): movements between the two would look limited.
DEPART_POS = "last"


@dataclass(frozen=True)
class ProbeReading:
    """What one probe measured in one run.

    Attributes:
        discharged: vehicles that arrived at the end of the probe's route in the window
            (crossed j; for a reference probe, reached the end of i).
        window: s.
    """

    discharged: int
    window: int

    @property
    def flow(self) -> float:
        """veh/h."""
        return self.discharged * 3600.0 / self.window


@dataclass(frozen=True)
class MergeReading:
    """What one merge probe measured in one run: the major and the minor movement's
    discharge at the end of the merge's outgoing link, in the same window."""

    major: ProbeReading
    minor: ProbeReading


def _od_index(vehicle: str) -> int:
    """``r12.345`` -> 12 (the probe scenario's vehicle names, ``{od}.{tag}``)."""
    return int(vehicle[1:vehicle.index(".")])


def run_probes(network: RoadNetwork, simulation: SimulationSettings,
               probes: tuple[MovementProbe | MergeProbe, ...], seed: int
               ) -> tuple[ProbeReading | MergeReading, ...]:
    """Run the probes of one group together (disjoint resources) with SUMO ``--seed seed``.

    Each probe feeds its streams (:attr:`~transrl_sumo.calibration.probes.MovementProbe.streams`):
    every step a saturated stream's insertion queue is topped up to ``lanes + 1`` vehicles
    waiting (depart = now), a stream at a rate gets the vehicles due by then (evenly spaced);
    all are inserted behind the last vehicle on their first link (:data:`DEPART_POS`).
    Arrivals at a stream's route end are counted in its probe's window ``[start, end)``. The
    run lasts until the last window ends. A movement probe reads one
    :class:`ProbeReading`, a merge probe a :class:`MergeReading`.
    """
    import libsumo

    duration = max(p.end for p in probes)
    streams = [(k, stream) for k, probe in enumerate(probes) for stream in probe.streams]
    routes = tuple(stream.route for _, stream in streams)
    with tempfile.TemporaryDirectory(prefix="transrl_calibration_") as tmp:
        scenario = probe_scenario(network, simulation, Path(tmp), "probes", routes, duration)
        session = SumoSession(scenario)
        session.start(seed)
        try:
            n = len(streams)
            saturated = np.array([stream.rate is None for _, stream in streams])
            target = np.array([stream.lanes + 1 for _, stream in streams])
            rate = np.array([0.0 if stream.rate is None else stream.rate / 3600.0
                             for _, stream in streams])
            added = np.zeros(n, dtype=np.int64)
            waiting = np.zeros(n, dtype=np.int64)
            discharged = np.zeros(n, dtype=np.int64)
            starts = np.array([probes[k].start for k, _ in streams])
            ends = np.array([probes[k].end for k, _ in streams])
            od_ids = [od.id for od in scenario.ods]
            for t in range(duration):
                # vehicles to add now: a saturated stream's shortfall, a rated one's due count
                due = np.where(saturated, np.maximum(target - waiting, 0),
                               np.floor(rate * (t + 1) + 1e-9).astype(np.int64) - added)
                short = np.flatnonzero(due > 0)
                if len(short):
                    ids, tags = [], []
                    for k in short:
                        for _ in range(int(due[k])):
                            ids.append(od_ids[k])
                            tags.append(str(added[k]))
                            added[k] += 1
                    waiting[short] += due[short]
                    session.add_vehicles(ids, np.zeros(len(ids), dtype=np.int64),
                                         np.full(len(ids), t, dtype=np.int64), tags,
                                         depart_pos=DEPART_POS)
                session.advance(t + 1)
                for vehicle in libsumo.simulation.getDepartedIDList():
                    waiting[_od_index(vehicle)] -= 1
                counting = (starts <= t) & (t < ends)
                for vehicle in libsumo.simulation.getArrivedIDList():
                    k = _od_index(vehicle)
                    if counting[k]:
                        discharged[k] += 1
        finally:
            session.close()
    readings: list[list[ProbeReading]] = [[] for _ in probes]
    for s, (k, _) in enumerate(streams):
        readings[k].append(ProbeReading(int(discharged[s]), probes[k].window))
    return tuple(MergeReading(*r) if isinstance(probe, MergeProbe) else r[0]
                 for probe, r in zip(probes, readings, strict=True))


def run_light(network: RoadNetwork, simulation: SimulationSettings,
              routes: tuple[tuple[tuple[str, ...], int], ...], flow: float, span: int,
              seed: int) -> tuple[tuple[float, ...], ...]:
    """Light demand: ``flow`` veh/h on each route, departing evenly over ``[0, span)`` s;
    per route, the times (s) its vehicles spent on the measured link (from the second
    they were first on it to the second they were first on the next one, or arrived), less
    the seconds they stood still (below :data:`STOPPED_SPEED_M_S`) when the link ends at a
    signal the CTM times (:func:`~transrl_sumo.ctm.network.timed_signals`): the CTM holds
    vehicles at its red lights itself, so the red time must not also slow the link; the
    braking and starting around a stop, which the CTM's signal does not have, stay in it
    (counting only the vehicles that came on green, without stopping, was tried on RESCO
    cologne8 with every signal timed: TTT -10 to -11 % of SUMO's instead of -6 to -8 %).
    The run lasts until every vehicle has arrived (at most ``span`` + 3600 s)."""
    import libsumo

    duration = span + 3600
    paths = tuple(route for route, _ in routes)
    measured = [index for _, index in routes]
    signals = timed_signals(network, simulation)
    at_signal = [index + 1 < len(route) and (route[index], route[index + 1]) in signals
                 for route, index in routes]
    with tempfile.TemporaryDirectory(prefix="transrl_calibration_") as tmp:
        scenario = probe_scenario(network, simulation, Path(tmp), "light", paths, duration)
        session = SumoSession(scenario)
        session.start(seed)
        try:
            count = int(round(flow * span / 3600.0))
            batches = sorted((int(t), k, j) for k in range(len(paths))
                             for j, t in enumerate(departure_times(count, 0, span)))
            session.add_vehicles([scenario.ods[k].id for _, k, _ in batches],
                                 np.zeros(len(batches), dtype=np.int64),
                                 np.array([t for t, _, _ in batches], dtype=np.int64),
                                 [str(j) for _, _, j in batches])
            times: list[list[float]] = [[] for _ in paths]
            # vehicle -> (route, entry s or None, seconds stood still on the link)
            watch: dict[str, tuple[int, int | None, int]] = {}
            route_index = libsumo.vehicle.getRouteIndex
            speed = libsumo.vehicle.getSpeed
            t = 0
            while t < duration:
                session.advance(t + 1)
                t += 1
                for vehicle in libsumo.simulation.getDepartedIDList():
                    watch[vehicle] = (_od_index(vehicle), None, 0)
                for vehicle in libsumo.simulation.getArrivedIDList():
                    k, entry, stopped = watch.pop(vehicle, (0, None, 0))
                    if entry is not None:
                        times[k].append(float(t - entry - stopped))
                for vehicle, (k, entry, stopped) in list(watch.items()):
                    index = route_index(vehicle)
                    if entry is None and index >= measured[k]:
                        entry = t
                        watch[vehicle] = (k, entry, stopped)
                    if entry is not None and index > measured[k]:
                        times[k].append(float(t - entry - stopped))
                        del watch[vehicle]
                    elif entry is not None and at_signal[k] and speed(vehicle) < STOPPED_SPEED_M_S:
                        watch[vehicle] = (k, entry, stopped + 1)
                if session.ledger.arrived == session.ledger.scheduled:
                    break
        finally:
            session.close()
    return tuple(tuple(ts) for ts in times)
