"""One live SUMO simulation driven through libsumo (or TraCI for the GUI).

libsumo holds a single simulation per process and silently restarts it on a second ``start``.
:class:`SumoSession` therefore keeps a process-wide record of the live session and refuses to
start a second one (run parallel environments in subprocesses, e.g. SB3 ``SubprocVecEnv``).
That record is the only module-level state of the package; it mirrors libsumo's own.

Time accounting (step length 1 s, time starts at 0). After the step that executes second ``t``
(``getTime()`` goes from t to t+1), SUMO records vehicles that arrived in it with arrival time
``t``. A vehicle scheduled at ``s`` and arriving at ``a`` therefore contributes ``a - s`` seconds
to SUMO's ``totalTravelTime + totalDepartDelay``. The session reproduces this exactly: each step
adds ``(#vehicles scheduled at or before t) - (#vehicles arrived so far, this step included)``
veh·s. Waiting to be inserted counts (the insertion backlog), and vehicles still travelling
at the cut-off are counted up to it.
"""

from __future__ import annotations

import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from transrl_sumo.errors import SimulationError
from transrl_sumo.scenario.model import Incident, Scenario
from transrl_sumo.sumo.options import SumoOptions
from transrl_sumo.sumo_home import sumo_binary

#: The live libsumo session of this process, if any (see module docstring).
_live_session: SumoSession | None = None

VEHICLE_TYPE = "DEFAULT_VEHTYPE"
DETECTOR_PREFIX = "transrl_e1_"


def route_id(od_id: str, path_index: int) -> str:
    """SUMO route id of path ``path_index`` of OD ``od_id``."""
    return f"{od_id}/{path_index}"


@dataclass
class TripLedger:
    """Running counts of one episode (veh, veh·s), updated once per simulation step."""

    cutoff: int
    scheduled_at: np.ndarray = field(init=False)  # vehicles scheduled per second, shape (cutoff,)
    scheduled_until: np.ndarray = field(init=False)  # cumulative, recomputed when vehicles added
    scheduled: int = 0
    departed: int = 0
    arrived: int = 0
    teleports: int = 0
    ttt: float = 0.0

    def __post_init__(self) -> None:
        self.scheduled_at = np.zeros(self.cutoff, dtype=np.int64)
        self.scheduled_until = np.zeros(self.cutoff, dtype=np.int64)

    def schedule(self, times: np.ndarray) -> None:
        """Register departures (integer seconds < cutoff)."""
        np.add.at(self.scheduled_at, times, 1)
        self.scheduled += len(times)
        self.scheduled_until = np.cumsum(self.scheduled_at)

    def pending(self, now: int) -> int:
        """Vehicles whose scheduled departure has passed but that are not yet inserted."""
        return int(self.scheduled_until[now - 1]) - self.departed if now > 0 else 0

    def in_system(self, now: int) -> int:
        """Vehicles scheduled before ``now`` and not arrived (waiting or driving)."""
        return (int(self.scheduled_until[now - 1]) if now > 0 else 0) - self.arrived


class SumoSession:
    """A SUMO simulation of one scenario; restartable for each episode."""

    def __init__(self, scenario: Scenario, options: SumoOptions | None = None) -> None:
        self.scenario = scenario
        self.options = options or SumoOptions()
        self._sim: Any = None
        self._workdir = Path(tempfile.mkdtemp(prefix="transrl_sumo_"))
        self._detector_file = self._write_detectors()
        self.now = 0
        self.ledger = TripLedger(cutoff=scenario.timing.cutoff)
        self._events: list[tuple[int, Incident, bool]] = []
        self._original_speed: dict[str, float] = {}
        #: (vehicle id, route id, scheduled departure s) of every vehicle added this episode
        self.vehicles: list[tuple[str, str, int]] = []

    # -- lifecycle -----------------------------------------------------------------------------

    @property
    def is_running(self) -> bool:
        return self._sim is not None

    def start(self, seed: int, incidents: tuple[Incident, ...] = ()) -> None:
        """(Re)start the simulation at time 0 with SUMO's ``--seed seed``."""
        global _live_session
        self.close()
        command = self._command(seed)
        if self.options.gui:
            import traci

            sim = traci
            try:
                traci.start(command)
            except Exception as exc:  # traci raises various types when sumo-gui cannot start
                raise SimulationError(f"could not start sumo-gui: {exc}") from None
        else:
            import libsumo

            if _live_session is not None or libsumo.simulation.isLoaded():
                raise SimulationError(
                    "a libsumo simulation is already running in this process; libsumo allows "
                    "one per process (close it, or use subprocess vector envs)")
            sim = libsumo
            try:
                libsumo.start(command)
            except libsumo.TraCIException as exc:
                raise SimulationError(f"SUMO refused to start: {exc}") from None
            _live_session = self
        self._sim = sim
        self.now = 0
        self.ledger = TripLedger(cutoff=self.scenario.timing.cutoff)
        self.vehicles = []
        for od in self.scenario.ods:
            for p, path in enumerate(od.paths):
                sim.route.add(route_id(od.id, p), list(path))
        self._events = sorted(
            [(int(np.ceil(i.start)), i, True) for i in incidents]
            + [(int(np.ceil(i.end)), i, False) for i in incidents],
            key=lambda event: (event[0], not event[2]))
        self._original_speed = {i.link: self.scenario.network.edges[i.link].speed
                                for i in incidents}

    def close(self) -> None:
        """End the simulation (SUMO writes its output files now)."""
        global _live_session
        if self._sim is not None:
            self._sim.close()
            self._sim = None
        if _live_session is self:
            _live_session = None

    def __del__(self) -> None:
        try:
            self.close()
            shutil.rmtree(self._workdir, ignore_errors=True)
        except Exception:
            pass

    def _command(self, seed: int) -> list[str]:
        binary = sumo_binary("sumo-gui" if self.options.gui else "sumo")
        command = [binary, "--net-file", str(self.scenario.network.net_file),
                   "--begin", "0", "--step-length", "1", "--seed", str(int(seed) % 2**31)]
        if self._detector_file is not None:
            command += ["--additional-files", str(self._detector_file)]
        return command + self.options.command_tail()

    def _write_detectors(self) -> Path | None:
        """E1 loops at mid-length of every lane of every observed link, period = interval."""
        if not self.scenario.observed_links:
            return None
        period = self.scenario.timing.interval
        lines = ["<additional>"]
        for link in self.scenario.observed_links:
            edge = self.scenario.network.edges[link]
            for lane in range(edge.lanes):
                lane_id = f"{link}_{lane}"
                lines.append(
                    f"  <inductionLoop id={quoteattr(DETECTOR_PREFIX + lane_id)} "
                    f"lane={quoteattr(lane_id)} pos=\"{edge.length / 2:.2f}\" "
                    f"period=\"{period}\" file=\"NUL\"/>")
        lines.append("</additional>")
        path = self._workdir / "detectors.add.xml"
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return path

    # -- control -------------------------------------------------------------------------------

    def add_vehicles(self, od_ids: list[str], path_indices: np.ndarray, departs: np.ndarray,
                     tags: list[str]) -> None:
        """Insert vehicles in the given order: vehicle i of OD ``od_ids[i]`` takes path
        ``path_indices[i]`` at ``departs[i]`` (s) and is named ``{od_ids[i]}.{tags[i]}``.

        Vehicles enter on the best lane at the highest safe speed (``departLane="best"``,
        ``departSpeed="max"``).
        """
        sim = self._require()
        cutoff = self.scenario.timing.cutoff
        if len(departs) and (departs.min() < self.now or departs.max() >= cutoff):
            raise ValueError("departures must lie between now and the cut-off")
        add = sim.vehicle.add
        rows = zip(od_ids, path_indices.tolist(), departs.tolist(), tags, strict=True)
        for od_id, p, t, tag in rows:
            vehicle, route = f"{od_id}.{tag}", route_id(od_id, p)
            add(vehicle, route, typeID=VEHICLE_TYPE, depart=str(t), departLane="best",
                departSpeed="max")
            self.vehicles.append((vehicle, route, t))
        self.ledger.schedule(np.asarray(departs, dtype=np.int64))

    def advance(self, until: int, stop_when_done: bool = False) -> None:
        """Simulate up to time ``until`` (s), keeping the ledger exact step by step.

        With ``stop_when_done`` the run stops early once every scheduled vehicle has arrived
        and no further departure is scheduled.
        """
        sim = self._require()
        until = min(until, self.scenario.timing.cutoff)
        ledger = self.ledger
        step = sim.simulationStep
        arrived_number = sim.simulation.getArrivedNumber
        departed_number = sim.simulation.getDepartedNumber
        teleport_number = sim.simulation.getStartingTeleportNumber
        scheduled_until = ledger.scheduled_until
        last_departure = int(np.flatnonzero(ledger.scheduled_at)[-1]) if ledger.scheduled else -1
        next_event = self._events[0][0] if self._events else None
        t = self.now
        while t < until:
            if next_event is not None and t >= next_event:
                self._apply_due_events(t)
                next_event = self._events[0][0] if self._events else None
            step()
            ledger.arrived += arrived_number()
            ledger.departed += departed_number()
            ledger.teleports += teleport_number()
            ledger.ttt += float(scheduled_until[t] - ledger.arrived)
            t += 1
            if stop_when_done and ledger.arrived == ledger.scheduled and t > last_departure:
                break
        self.now = t

    def _apply_due_events(self, t: int) -> None:
        sim = self._require()
        while self._events and self._events[0][0] <= t:
            _, incident, begins = self._events.pop(0)
            lanes = [f"{incident.link}_{k}" for k in range(incident.lanes_closed)]
            if begins:
                for lane in lanes:
                    sim.lane.setDisallowed(lane, ["all"])
                sim.edge.setMaxSpeed(incident.link, incident.speed)
            else:
                for lane in lanes:
                    sim.lane.setDisallowed(lane, [])  # note: setAllowed([]) would keep it closed
                sim.edge.setMaxSpeed(incident.link, self._original_speed[incident.link])

    # -- measurement ---------------------------------------------------------------------------

    def detector_readings(self) -> tuple[np.ndarray, np.ndarray]:
        """Flow (veh/h) and mean speed (m/s) per observed link over the last completed period.

        Speed is the count-weighted mean over lanes. When no vehicle passed: the link's speed
        limit if the link is empty (free flow), 0 if vehicles are on it (a standing queue).
        """
        sim = self._require()
        period = self.scenario.timing.interval
        flows, speeds = [], []
        for link in self.scenario.observed_links:
            edge = self.scenario.network.edges[link]
            counts, weighted = 0, 0.0
            for lane in range(edge.lanes):
                detector = f"{DETECTOR_PREFIX}{link}_{lane}"
                n = sim.inductionloop.getLastIntervalVehicleNumber(detector)
                if n > 0:
                    counts += n
                    weighted += n * sim.inductionloop.getLastIntervalMeanSpeed(detector)
            flows.append(counts * 3600.0 / period)
            if counts > 0:
                speeds.append(weighted / counts)
            else:
                empty = sim.edge.getLastStepVehicleNumber(link) == 0
                speeds.append(edge.speed if empty else 0.0)
        return np.array(flows, dtype=float), np.array(speeds, dtype=float)

    def write_route_file(self, path: Path) -> None:
        """Write this episode's vehicles and routes as a SUMO route file (sorted by departure),
        so the raw ``sumo`` binary can replay exactly the same demand (benchmarks, debugging)."""
        lines = ["<routes>"]
        for od in self.scenario.ods:
            for p, edges in enumerate(od.paths):
                lines.append(f"  <route id={quoteattr(route_id(od.id, p))} "
                             f"edges={quoteattr(' '.join(edges))}/>")
        for vehicle, route, depart in sorted(self.vehicles, key=lambda v: v[2]):  # stable
            lines.append(f"  <vehicle id={quoteattr(vehicle)} route={quoteattr(route)} "
                         f"depart=\"{depart}\" departLane=\"best\" departSpeed=\"max\"/>")
        lines.append("</routes>")
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")

    @property
    def detector_file(self) -> Path | None:
        """The additional file defining the E1 loops of the observed links."""
        return self._detector_file

    def vehicles_in_network(self) -> int:
        """Vehicles currently driving (inserted and not arrived)."""
        return int(self._require().vehicle.getIDCount())

    def _require(self) -> Any:
        if self._sim is None:
            raise SimulationError("the SUMO session is not running (call start first)")
        return self._sim
