"""En-route guidance: controlled ODs rerouted with ``setRoute`` at their decision edge.

With ``[guidance] mode = "en-route"`` (:class:`~transrl_sumo.scenario.model.GuidanceSettings`)
a controlled OD whose paths split after the origin is guided where variable message signs
would stand: on its *decision edge*, the last edge of the longest common prefix of its paths
(:attr:`~transrl_sumo.scenario.model.ODPair.decision_edge`). Its vehicles depart on the
common prefix of its paths (route ``{od}/prefix``, origin to decision edge: upstream they
choose lanes for no path in particular) and, on reaching the decision edge, get the path the
ratios of that moment choose. (Departing on the first path instead made every vehicle queue
in the lanes of that path before the split: on tests/data/guidance at 9000 veh/h, seed 5,
TTT 125 480 veh·s against 68 717 with departure assignment.)

* **Which interval.** A vehicle first seen on its decision edge at the end of the 1-s step
  that executes second ``s`` (SUMO's time is then ``s + 1``) reached it in second ``s`` (SUMO
  records ``s`` as its exit time from the edge before) and takes the ratios of interval
  ``floor(s / interval)``: the ratios set for that interval by the step that simulates it,
  whatever its departure interval. After the horizon (clearance, insertion backlog) the
  last interval's ratios and sequence go on. An interval whose ratios are all 0 (allowed
  only when none of its own vehicles depart) uses the latest earlier interval's.
* **Which path.** The vehicles of an OD reaching the decision edge in one interval are split
  by :func:`~transrl_sumo.actions.next_path`: after every vehicle the counts are the
  largest-remainder split of the vehicles so far (the rule of departure assignment, for a
  number of vehicles not known in advance; always with two paths, with more but for rare
  steps, see :mod:`transrl_sumo.actions`), mixed evenly in time. Vehicles are taken in
  SUMO's order of ``edge.getLastStepVehicleIDs`` (deterministic).
* **How.** ``vehicle.setRoute`` with the chosen path from the decision edge on (a route must
  start with the vehicle's current edge), at the first step the vehicle is on it, so it has
  the whole edge to change lanes. SUMO's ``--vehroute-output`` then lists the replaced prefix
  route and the driven path, from the origin.

Detection costs one ``edge.getLastStepVehicleIDs`` per decision edge and step while vehicles
of its ODs are still to be guided. Every decision edge is at least
:data:`~transrl_sumo.scenario.model.MIN_DECISION_EDGE_S` long at its speed limit (checked
when the scenario is loaded), so no vehicle passes it between two steps. (A vehicle teleported
past it, possible only when teleports are re-enabled, would end its trip there.)
"""

from __future__ import annotations

from typing import Any

import numpy as np

from transrl_sumo.actions import next_path
from transrl_sumo.scenario.model import Scenario

#: Path index of the route en-route vehicles depart on: the common prefix of the OD's paths.
PREFIX = -1
#: Path given when no interval so far had ratios (not all 0): the OD's first path.
DEFAULT_PATH = 0


class EnRouteGuidance:
    """The en-route state of one episode: vehicles still to be guided, ratios per interval,
    vehicles assigned per OD, interval and path, and every decision taken."""

    def __init__(self, scenario: Scenario) -> None:
        ods, timing = scenario.ods, scenario.timing
        self.interval, self.intervals = timing.interval, timing.intervals
        #: indices (scenario order) of the ODs guided at their decision edge
        self.ods = scenario.en_route_ods
        self._edge = {i: ods[i].decision_edge for i in self.ods}
        self._tails = {i: [list(path[ods[i].decision_index:]) for path in ods[i].paths]
                       for i in self.ods}
        #: origin to decision edge, per guided OD: the route its vehicles depart on
        self.prefixes = {i: ods[i].paths[0][: ods[i].decision_index + 1] for i in self.ods}
        #: per guided OD and interval: (ratios as floats, their numpy sum) or None
        self._ratios: dict[int, list[tuple[list[float], float] | None]] = {
            i: [None] * timing.intervals for i in self.ods}
        #: vehicles assigned at the decision edge, per guided OD, interval and path
        self._assigned = {i: [[0] * ods[i].n_paths for _ in range(timing.intervals)]
                          for i in self.ods}
        #: vehicle id -> OD index of the vehicles still to be guided, per decision edge
        self.waiting: dict[str, dict[str, int]] = {edge: {} for edge in self._edge.values()}
        #: (vehicle id, second s it reached its decision edge, path index), in order
        self.decisions: list[tuple[str, int, int]] = []

    @property
    def assigned(self) -> dict[int, np.ndarray]:
        """Vehicles assigned at the decision edge, per guided OD: shape (intervals, paths)."""
        return {i: np.array(rows, dtype=np.int64) for i, rows in self._assigned.items()}

    def guides(self, od_index: int) -> bool:
        """Whether OD ``od_index`` is guided at its decision edge."""
        return od_index in self._edge

    def set_ratios(self, od_index: int, k: int, weights: np.ndarray) -> None:
        """Ratios of OD ``od_index`` for the vehicles reaching its decision edge in interval
        ``k`` (checked by the caller; all-zero ratios are ignored, see module docstring)."""
        total = float(weights.sum())
        if total > 0:
            self._ratios[od_index][k] = (weights.tolist(), total)

    def expect(self, vehicle: str, od_index: int) -> None:
        """Watch for ``vehicle`` (of OD ``od_index``, inserted on the prefix route)."""
        self.waiting[self._edge[od_index]][vehicle] = od_index

    def ratios_at(self, od_index: int, k: int) -> tuple[list[float], float]:
        """The ratios in force in interval ``k`` and their sum: its own, else the latest
        earlier ones, else everyone on the default path."""
        for ratios in reversed(self._ratios[od_index][: k + 1]):
            if ratios is not None:
                return ratios
        default = [0.0] * len(self._tails[od_index])
        default[DEFAULT_PATH] = 1.0
        return default, 1.0

    def observe(self, sim: Any, second: int) -> list[tuple[str, int, int]]:
        """Guide the vehicles that reached a decision edge in the step that executed
        ``second`` (s); return their (vehicle id, OD index, path index)."""
        k = min(second // self.interval, self.intervals - 1)
        decided = []
        for edge, waiting in self.waiting.items():
            if not waiting:
                continue
            ids = sim.edge.getLastStepVehicleIDs(edge)
            arrived = waiting.keys() & ids  # in C: most steps find nobody new
            if not arrived:
                continue
            for vehicle in sorted(arrived, key=ids.index) if len(arrived) > 1 else arrived:
                od_index = waiting.pop(vehicle)
                counts = self._assigned[od_index][k]
                path = next_path(counts, *self.ratios_at(od_index, k))
                counts[path] += 1
                sim.vehicle.setRoute(vehicle, self._tails[od_index][path])
                self.decisions.append((vehicle, second, path))
                decided.append((vehicle, od_index, path))
        return decided
