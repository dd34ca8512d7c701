"""SUMO as a :class:`~transrl_sumo.dta.loading.NetworkLoader`: the same DTA code on the true system.

A loading runs one SUMO episode (fixed seed, so repeated loadings of the same ratios agree)
with the given vehicles per OD and interval and the given path ratios of *every* OD
(controlled or not), the way :class:`~transrl_sumo.sumo.env.RoutingEnv` runs an episode: the
session inserts interval k's vehicles (:meth:`SumoSession.insert_interval`, with the float64
ratios as given: no action encoding), simulates to the end of k, and after the last interval
runs the clearance until every vehicle arrived or the cut-off. TTT and the end time come from
the session's ledger; every vehicle's edge exit times from SUMO's ``--vehroute-output``
(``exit-times``) build the cumulative counts per link; the origin queue of a vehicle spans
its scheduled to its actual departure. Vehicle counts are rounded to integers. With en-route
guidance (``[guidance] mode = "en-route"``) the session applies interval k's ratios to the
vehicles reaching their OD's decision edge in k, as in the env.

libsumo allows one simulation per process: do not run a loading while another simulation of
the same process is live.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from transrl_sumo.dta.loading import Loading, arrivals_per_interval
from transrl_sumo.scenario.model import Scenario
from transrl_sumo.sumo.options import SumoOptions
from transrl_sumo.sumo.session import SumoSession, prefix_routes, route_id


class SumoLoader:
    """Loads demand in SUMO (deterministic for a given ``seed``)."""

    name = "sumo"

    def __init__(self, scenario: Scenario, options: SumoOptions | None = None,
                 seed: int = 0) -> None:
        self.scenario = scenario
        self.options = options or SumoOptions()
        self.seed = seed
        used = list(scenario.used_links)
        self.origins = list(scenario.origin_links)
        self.link_ids = tuple(used)
        self._link_index = {link: i for i, link in enumerate(used)}
        edges = scenario.network.edges
        self.free_flow_time = np.array([edges[e].free_flow_time for e in used]
                                       + [0.0] * len(self.origins))
        path_od, path_index, path_links = [], [], []
        self._route_links: dict[str, np.ndarray] = {}
        for i, od in enumerate(scenario.ods):
            queue = len(used) + self.origins.index(od.origin)
            for p, path in enumerate(od.paths):
                links = np.array([queue] + [self._link_index[e] for e in path], dtype=np.int64)
                path_od.append(i)
                path_index.append(p)
                path_links.append(links)
                self._route_links[route_id(od.id, p)] = links
        for route, edges in prefix_routes(scenario).items():  # en route, until guided
            queue = len(used) + self.origins.index(edges[0])
            self._route_links[route] = np.array([queue] + [self._link_index[e] for e in edges],
                                                dtype=np.int64)
        self.path_od = np.array(path_od, dtype=np.int64)
        self.path_index = np.array(path_index, dtype=np.int64)
        self.path_links = tuple(path_links)

    def load(self, vehicles: np.ndarray, ratios: list[np.ndarray]) -> Loading:
        """Load ``vehicles`` (n_ods, intervals) split by ``ratios`` (per OD in scenario order,
        intervals x paths; used as given, float64, for controlled and uncontrolled ODs)."""
        counts = np.rint(np.asarray(vehicles, dtype=float)).astype(np.int64)
        timing = self.scenario.timing
        shape = (len(self.scenario.ods), timing.intervals)
        if counts.shape != shape or len(ratios) != shape[0]:
            raise ValueError(f"need vehicles of shape {shape} and {shape[0]} ratio arrays")
        with tempfile.TemporaryDirectory(prefix="transrl_sumo_loader_") as tmp:
            routes_file = Path(tmp) / "vehroutes.xml"
            extra = ("--vehroute-output", str(routes_file), "--vehroute-output.exit-times",
                     "true", "--vehroute-output.write-unfinished", "true")
            options = SumoOptions(time_to_teleport=self.options.time_to_teleport,
                                  extra_args=self.options.extra_args + extra)
            session = SumoSession(self.scenario, options)
            try:
                session.start(self.seed)
                for k in range(timing.intervals):
                    session.insert_interval(k, counts[:, k], [r[k] for r in ratios])
                    session.advance((k + 1) * timing.interval)
                session.advance(timing.cutoff, stop_when_done=True)
                scheduled, end, ttt = session.vehicles, session.now, session.ledger.ttt
            finally:
                session.close()  # SUMO writes the route file now
            return self._curves(routes_file, scheduled, end, ttt)

    def _curves(self, routes_file: Path, scheduled: list[tuple[str, str, int]], end: int,
                ttt: float) -> Loading:
        n_links = len(self.free_flow_time)
        entries: list[list[float]] = [[] for _ in range(n_links)]
        exits: list[list[float]] = [[] for _ in range(n_links)]
        departed: dict[str, float] = {}
        arrivals: list[float] = []
        for vehicle in ET.parse(routes_file).getroot().iter("vehicle"):
            vid = vehicle.get("id")
            depart = float(vehicle.get("depart"))
            departed[vid] = depart
            route = _driven_route(vehicle)
            edges = route.get("edges").split()
            exit_times = [float(x) for x in (route.get("exitTimes") or "").split()]
            t = depart
            for i, edge in enumerate(edges):
                link = self._link_index[edge]
                entries[link].append(t)
                if i < len(exit_times):
                    exits[link].append(exit_times[i])
                    t = exit_times[i]
                else:
                    break
            if vehicle.get("arrival") not in (None, "-1", "-1.00"):
                arrivals.append(float(vehicle.get("arrival")))
        for vid, route, sched in scheduled:
            queue = self._route_links[route][0]
            entries[queue].append(float(sched))
            if vid in departed:
                exits[queue].append(departed[vid])
        times = np.arange(end + 1, dtype=float)

        def cumulative(events: list[float]) -> np.ndarray:
            return np.searchsorted(np.sort(np.asarray(events)), times, side="right").astype(float)

        entered = np.stack([cumulative(e) for e in entries], axis=1)
        exited = np.stack([cumulative(e) for e in exits], axis=1)
        timing = self.scenario.timing
        return Loading(
            times=times, entered=entered, exited=exited, free_flow_time=self.free_flow_time,
            path_links=self.path_links, path_od=self.path_od, path_index=self.path_index,
            ttt=float(ttt),
            arrivals_per_interval=arrivals_per_interval(
                times, cumulative(arrivals), timing.interval, timing.intervals))


def _driven_route(vehicle: ET.Element) -> ET.Element:
    """The ``<route>`` a vehicle of ``--vehroute-output`` drove: its only one, or after an
    en-route reroute the last of its ``<routeDistribution>`` (the replaced default route
    comes first; the last lists the driven edges from the origin with their exit times)."""
    route = vehicle.find("route")
    return route if route is not None else vehicle.findall("routeDistribution/route")[-1]
