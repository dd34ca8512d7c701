"""One live SUMO simulation driven through libsumo (or TraCI for the GUI).

libsumo holds a single simulation per process and silently restarts it on a second ``start``.
:class:`SumoSession` therefore keeps a process-wide record of the live session and refuses to
start a second one (run parallel environments in subprocesses, e.g. SB3 ``SubprocVecEnv``).
That record is the only module-level state of the package; it mirrors libsumo's own.

SUMO writes its own ``Error:`` lines to the process's stderr (file descriptor 2, below Python)
before libsumo raises. While SUMO starts, the session captures them and folds the first into
a one-line :class:`SimulationError` whose ``detail`` attribute keeps the full text. The
detector file lives in a temporary directory from :meth:`SumoSession.start` to
:meth:`SumoSession.close` (also removed at process exit).

Time accounting (step length 1 s, time starts at 0). After the step that executes second ``t``
(``getTime()`` goes from t to t+1), SUMO records vehicles that arrived in it with arrival time
``t``. A vehicle scheduled at ``s`` and arriving at ``a`` therefore contributes ``a - s`` seconds
to SUMO's ``totalTravelTime + totalDepartDelay``. The session reproduces this exactly: each step
adds ``(#vehicles scheduled at or before t) - (#vehicles arrived so far, this step included)``
veh·s. Waiting to be inserted counts (the insertion backlog), and vehicles still travelling
at the cut-off are counted up to it. The same holds in SUMO's mesoscopic model (``[simulation]
mode = "meso"``, options from :func:`~transrl_sumo.sumo.options.simulation_options`), whose
detector readings are described at :class:`_MesoReadings`, and with en-route guidance
(``[guidance] mode = "en-route"``, :mod:`transrl_sumo.sumo.guidance`), which changes routes, not
the accounting.
"""

from __future__ import annotations

import contextlib
import io
import multiprocessing.util
import os
import shutil
import sys
import tempfile
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from xml.sax.saxutils import quoteattr

import numpy as np

from transrl_sumo.actions import interleave, largest_remainder
from transrl_sumo.demand import departure_times
from transrl_sumo.errors import SimulationError
from transrl_sumo.scenario.model import VEHICLE_KEYS, Incident, Scenario
from transrl_sumo.sumo.guidance import PREFIX, EnRouteGuidance
from transrl_sumo.sumo.options import SumoOptions, simulation_options
from transrl_sumo.sumo_home import sumo_binary

#: The live libsumo session of this process, if any (see module docstring).
_live_session: SumoSession | None = None

VEHICLE_TYPE = "DEFAULT_VEHTYPE"
#: The type of the vehicles of a scenario with a ``[vehicle]`` table (a copy of SUMO's
#: default car with that table's values).
SCENARIO_VEHICLE_TYPE = "transrl_car"
DETECTOR_PREFIX = "transrl_e1_"
#: Meso: one induction loop per observed link (SUMO's meso loops count the whole edge's
#: segment, every lane), never reset during an episode (period: the cut-off + 1 s).
MESO_DETECTOR_PREFIX = "transrl_meso_"
#: Name prefix of a session's temporary directory (holds the detector file while it runs).
WORKDIR_PREFIX = "transrl_sumo_"
#: Connection attempts to sumo-gui, 1 s apart (TraCI's default, 60, relaunches sumo-gui on
#: a new port each time: a minute and 180 console lines when it cannot open a display).
GUI_CONNECT_RETRIES = 10


def route_id(od_id: str, path_index: int) -> str:
    """SUMO route id of path ``path_index`` of OD ``od_id`` (``{od}/prefix`` for
    :data:`~transrl_sumo.sumo.guidance.PREFIX`, the en-route departure route)."""
    return f"{od_id}/prefix" if path_index == PREFIX else f"{od_id}/{path_index}"


def prefix_routes(scenario: Scenario) -> dict[str, tuple[str, ...]]:
    """Route id -> edges of the prefix route of every en-route OD (origin to decision edge)."""
    return {route_id(scenario.ods[i].id, PREFIX):
            scenario.ods[i].paths[0][: scenario.ods[i].decision_index + 1]
            for i in scenario.en_route_ods}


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


class _StderrCapture:
    """Send file descriptor 2 to an unnamed temporary file while the ``with`` block runs.

    SUMO's C++ code (libsumo, and the sumo-gui child process) writes its ``Error:`` lines
    straight to the process's stderr, below Python's ``sys.stderr``; this is the only way to
    keep them off the console. ``text`` holds what was written once the block has ended.
    """

    def __init__(self) -> None:
        self.text = ""

    def __enter__(self) -> _StderrCapture:
        sys.stderr.flush()
        self._file = tempfile.TemporaryFile()
        self._saved = os.dup(2)
        os.dup2(self._file.fileno(), 2)
        return self

    def __exit__(self, *exc_info: object) -> None:
        sys.stderr.flush()
        os.dup2(self._saved, 2)
        os.close(self._saved)
        self._file.seek(0)
        self.text = self._file.read().decode("utf-8", errors="replace")
        self._file.close()

    def replay(self) -> None:
        """Pass the captured text on to stderr unchanged (SUMO's messages of a good start)."""
        if self.text:
            os.write(2, self.text.encode("utf-8"))


def first_sumo_error(text: str) -> str | None:
    """SUMO's first ``Error:`` message with its indented continuation lines, on one line;
    without one, the first non-empty line; None for empty text."""
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("Error:"):
            parts = [line.removeprefix("Error:")]
            for more in lines[i + 1:]:
                if not more[:1].isspace():
                    break
                parts.append(more)
            return " ".join(" ".join(parts).split())
    return next((" ".join(line.split()) for line in lines if line.strip()), None)


def sumo_failure(prefix: str, exc: BaseException, output: str) -> SimulationError:
    """A one-line SimulationError ``"{prefix}: {SUMO's first error}"``; SUMO's whole output
    and the original exception are kept on its ``detail`` attribute (the CLI shows it under
    ``--verbose``)."""
    first = first_sumo_error(output) or " ".join(str(exc).split()) or type(exc).__name__
    error = SimulationError(f"{prefix}: {first}")
    error.detail = "\n".join(part for part in (output.rstrip(), f"{type(exc).__name__}: {exc}")
                             if part)
    return error


def _path_weights(od_id: str, n_paths: int, ratios: Sequence[float] | np.ndarray,
                  vehicles: int) -> np.ndarray:
    """One OD's path ratios as float64, checked (see :meth:`SumoSession.insert_interval`)."""
    weights = np.asarray(ratios, dtype=float)
    if weights.shape != (n_paths,):
        raise ValueError(f"OD {od_id!r} has {n_paths} paths, got ratios of shape {weights.shape}")
    if not np.all(np.isfinite(weights)) or np.any(weights < 0):
        raise ValueError(f"OD {od_id!r}: path ratios must be finite and >= 0, got {weights}")
    if vehicles and weights.sum() <= 0:
        raise ValueError(f"OD {od_id!r}: path ratios are all 0 for {vehicles} vehicles")
    return weights


def _require_display() -> None:
    """Refuse sumo-gui at once when no display is set (TraCI would retry for a minute)."""
    if sys.platform == "win32" or os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"):
        return
    raise SimulationError("sumo-gui needs a display, but neither DISPLAY nor WAYLAND_DISPLAY is "
                          "set (run without --gui, or under xvfb-run)")


class _MesoReadings:
    """Detector readings in SUMO's mesoscopic model, per observed link and control interval.

    Meso has no per-lane positions, and libsumo gives a meso induction loop's running
    interval only (``getIntervalVehicleNumber``; the "last interval" getters are "not
    applicable for meso"). So:

    * **flow** (veh/h): vehicles counted by SUMO's meso induction loop at mid-length of the
      link (it counts the vehicles entering that segment, all lanes) during the interval:
      the difference of the never-reset loop's count between interval ends, x 3600 /
      interval. Same unit and normalisation as micro's sum over lanes.
    * **speed** (m/s): Edie's space-mean speed on the link over the interval,
      sum_t n_t v_t / sum_t n_t with n_t the vehicles on the link after second t and v_t their
      mean speed (``edge.getLastStepVehicleNumber`` / ``getLastStepMeanSpeed``): distance
      driven on the link / time spent on it. Nobody on the link all interval: its speed
      limit (free flow); vehicles standing all interval: 0.

    Readings of the interval ending at ``k * interval`` are taken in the step that reaches
    it; :attr:`last_flows` / :attr:`last_speeds` hold the last completed interval (zeros and
    speed limits before the first).
    """

    def __init__(self, scenario: Scenario) -> None:
        self.links = scenario.observed_links
        self.loops = [f"{MESO_DETECTOR_PREFIX}{link}_0" for link in self.links]
        self.limits = np.array([scenario.network.edges[e].speed for e in self.links], float)
        self.interval = scenario.timing.interval
        self.vehicle_seconds = np.zeros(len(self.links))  # sum_t n_t, veh·s
        self.distance = np.zeros(len(self.links))  # sum_t n_t v_t, veh·m
        self.counted = np.zeros(len(self.links))  # loop counts up to the last interval end
        self.last_flows = np.zeros(len(self.links))
        self.last_speeds = self.limits.copy()

    def sample(self, sim: Any) -> None:
        """Add one second's vehicles and speeds on every observed link."""
        count, speed = sim.edge.getLastStepVehicleNumber, sim.edge.getLastStepMeanSpeed
        for i, link in enumerate(self.links):
            n = count(link)
            if n:
                self.vehicle_seconds[i] += n
                self.distance[i] += n * speed(link)

    def close_period(self, sim: Any) -> None:
        """Turn the running sums into the readings of the interval that just ended."""
        counts = np.array([sim.inductionloop.getIntervalVehicleNumber(d) for d in self.loops],
                          dtype=float)
        self.last_flows = (counts - self.counted) * 3600.0 / self.interval
        self.counted = counts
        occupied = self.vehicle_seconds > 0
        self.last_speeds = np.where(occupied, self.distance / np.maximum(self.vehicle_seconds,
                                                                         1.0), self.limits)
        self.vehicle_seconds[:] = 0.0
        self.distance[:] = 0.0


class SumoSession:
    """A SUMO simulation of one scenario; restartable for each episode."""

    def __init__(self, scenario: Scenario, options: SumoOptions | None = None) -> None:
        self.scenario = scenario
        self.options = options or SumoOptions()
        self._sim: Any = None
        self._workdir: Path | None = None  # created by start(), removed by close()
        self._remove_workdir: Callable[[], object] | None = None
        self._detector_file: Path | None = None
        self.now = 0
        self.ledger = TripLedger(cutoff=scenario.timing.cutoff)
        self._events: list[tuple[int, Incident, bool]] = []
        self._original_speed: dict[str, float] = {}
        #: (vehicle id, route id, scheduled departure s) of every vehicle added this episode;
        #: with en-route guidance the route is ``{od}/prefix`` until the vehicle is guided at
        #: its decision edge, then the path it was given
        self.vehicles: list[tuple[str, str, int]] = []
        self._row: dict[str, int] = {}  # vehicle id -> index in self.vehicles
        self._meso = _MesoReadings(scenario) if scenario.simulation.meso else None
        #: en-route guidance of this episode (None in departure mode or without en-route ODs)
        self.guidance: EnRouteGuidance | None = None

    # -- lifecycle -----------------------------------------------------------------------------

    @property
    def is_running(self) -> bool:
        return self._sim is not None

    def start(self, seed: int, incidents: tuple[Incident, ...] = ()) -> None:
        """(Re)start the simulation at time 0 with SUMO's ``--seed seed``.

        Raises:
            SimulationError: (one line) when a libsumo simulation is already live in this
                process, when ``gui`` is set without a display, or when SUMO does not start:
                the message then carries SUMO's first error line, and the exception's
                ``detail`` everything SUMO wrote (which is kept off the console).
        """
        global _live_session
        self.close()
        self.options.check_output_files()
        if self.options.gui:
            sumo_binary("sumo-gui")  # one line if it is missing
            _require_display()
        else:
            import libsumo

            if _live_session is not None or libsumo.simulation.isLoaded():
                raise SimulationError(
                    "a libsumo simulation is already running in this process; libsumo allows "
                    "one per process (close it, or use subprocess vector envs)")
        self._create_workdir()
        command = self._command(seed)
        try:
            if self.options.gui:
                self._sim = self._start_gui(command)
            else:
                self._sim = self._start_libsumo(command)
                _live_session = self
        finally:
            if self._sim is None:
                self._discard_workdir()
        self.now = 0
        self.ledger = TripLedger(cutoff=self.scenario.timing.cutoff)
        self.vehicles = []
        self._row = {}
        if self._meso is not None:
            self._meso = _MesoReadings(self.scenario)
        self.guidance = EnRouteGuidance(self.scenario) if self.scenario.en_route_ods else None
        self._events = sorted(
            [(int(np.ceil(i.start)), i, True) for i in incidents]
            + [(int(np.ceil(i.end)), i, False) for i in incidents],
            key=lambda event: (event[0], not event[2]))
        self._original_speed = {i.link: self.scenario.network.edges[i.link].speed
                                for i in incidents}

    def _start_libsumo(self, command: list[str]) -> Any:
        """Start libsumo and add the routes, SUMO's own messages captured."""
        import libsumo

        capture = _StderrCapture()
        try:
            with capture:
                libsumo.start(command)
                self._add_routes(libsumo)
        except (libsumo.TraCIException, libsumo.FatalTraCIError) as exc:
            error = sumo_failure("SUMO refused to start", exc, capture.text)
            if libsumo.simulation.isLoaded():
                try:
                    libsumo.close()
                except (libsumo.TraCIException, libsumo.FatalTraCIError) as stuck:
                    error.detail += (f"\nlibsumo could not close after the failure ({stuck}): "
                                     "it cannot start again in this process")
            raise error from None
        capture.replay()
        return libsumo

    def _start_gui(self, command: list[str]) -> Any:
        """Start sumo-gui through TraCI, its messages and TraCI's captured.

        On a port of our choosing TraCI launches sumo-gui once and gives up as soon as it
        exits (about 1 s), instead of relaunching it. sumo-gui inherits the captured stderr:
        its later console messages are not shown (they are in its own message window).
        """
        import traci
        from sumolib.miscutils import getFreeSocketPort

        capture, chatter = _StderrCapture(), io.StringIO()
        try:
            with capture, contextlib.redirect_stdout(chatter), warnings.catch_warnings():
                warnings.simplefilter("ignore")  # TraCI warns on every retry
                traci.start(command, port=getFreeSocketPort(), numRetries=GUI_CONNECT_RETRIES)
                self._add_routes(traci)
        except Exception as exc:  # traci raises various types when sumo-gui cannot start
            with contextlib.suppress(Exception):
                traci.close()
            raise sumo_failure("could not start sumo-gui", exc,
                               capture.text + chatter.getvalue()) from None
        return traci

    @property
    def vehicle_type(self) -> str:
        """The type id every vehicle is inserted with."""
        return VEHICLE_TYPE if self.scenario.vehicle.is_default else SCENARIO_VEHICLE_TYPE

    def _add_routes(self, sim: Any) -> None:
        vehicle = self.scenario.vehicle
        if not vehicle.is_default:  # a copy of the default car with the scenario's values
            types = sim.vehicletype
            types.copy(VEHICLE_TYPE, SCENARIO_VEHICLE_TYPE)
            for setter, value in ((types.setLength, vehicle.length),
                                  (types.setMinGap, vehicle.min_gap),
                                  (types.setAccel, vehicle.accel),
                                  (types.setDecel, vehicle.decel),
                                  (types.setImperfection, vehicle.sigma),
                                  (types.setTau, vehicle.tau),
                                  (types.setMaxSpeed, vehicle.max_speed)):
                setter(SCENARIO_VEHICLE_TYPE, value)
        for od in self.scenario.ods:
            for p, path in enumerate(od.paths):
                sim.route.add(route_id(od.id, p), list(path))
        for route, edges in prefix_routes(self.scenario).items():
            sim.route.add(route, list(edges))

    def close(self) -> None:
        """End the simulation (SUMO writes its output files now) and remove the temporary
        directory."""
        global _live_session
        try:
            if self._sim is not None:
                sim, self._sim = self._sim, None
                sim.close()
        finally:
            if _live_session is self:
                _live_session = None
            self._discard_workdir()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass

    def _create_workdir(self) -> None:
        """Create the temporary directory and write the detector file into it.

        It is removed by :meth:`close`, and otherwise when the session is garbage-collected
        or the process exits, including a ``multiprocessing`` worker (which skips ``atexit``
        and ``weakref.finalize``, but runs ``multiprocessing.util.Finalize`` callbacks).
        """
        if self._workdir is not None:
            return
        path = tempfile.mkdtemp(prefix=WORKDIR_PREFIX)
        self._workdir = Path(path)
        self._remove_workdir = multiprocessing.util.Finalize(
            self, shutil.rmtree, args=(path,), kwargs={"ignore_errors": True}, exitpriority=0)
        self._detector_file = self._write_detectors(self._workdir)

    def _discard_workdir(self) -> None:
        if self._remove_workdir is not None:
            self._remove_workdir()  # runs once, then unregisters itself
        self._workdir = self._remove_workdir = self._detector_file = None

    def _command(self, seed: int) -> list[str]:
        binary = sumo_binary("sumo-gui" if self.options.gui else "sumo")
        command = [binary, "--net-file", str(self.scenario.network.net_file),
                   "--begin", "0", "--step-length", "1", "--seed", str(int(seed) % 2**31)]
        if self._detector_file is not None:
            command += ["--additional-files", str(self._detector_file)]
        command += simulation_options(self.scenario.simulation)
        return command + self.options.command_tail()

    def _write_detectors(self, workdir: Path) -> Path | None:
        """E1 loops at mid-length of every lane of every observed link, period = interval;
        in meso one loop per observed link (on lane 0: a meso loop counts every lane) that
        is never reset (period: the cut-off + 1 s), read as cumulative counts."""
        if not self.scenario.observed_links:
            return None
        meso = self.scenario.simulation.meso
        period = self.scenario.timing.cutoff + 1 if meso else self.scenario.timing.interval
        prefix = MESO_DETECTOR_PREFIX if meso else DETECTOR_PREFIX
        lines = ["<additional>"]
        for link in self.scenario.observed_links:
            edge = self.scenario.network.edges[link]
            for lane in range(1 if meso else edge.lanes):
                lane_id = f"{link}_{lane}"
                lines.append(
                    f"  <inductionLoop id={quoteattr(prefix + lane_id)} "
                    f"lane={quoteattr(lane_id)} pos=\"{edge.length / 2:.2f}\" "
                    f"period=\"{period}\" file=\"NUL\"/>")
        lines.append("</additional>")
        path = workdir / "detectors.add.xml"
        path.write_text("\n".join(lines) + "\n", encoding="utf-8")
        return path

    # -- control -------------------------------------------------------------------------------

    def insert_interval(self, k: int, counts: Sequence[int] | np.ndarray,
                        ratios: Sequence[Sequence[float] | np.ndarray]) -> dict[str, list[float]]:
        """Insert the vehicles of every OD departing in demand interval ``k``.

        ``counts[i]`` vehicles of OD ``i`` (scenario order) are scheduled evenly over
        ``[k * interval, (k + 1) * interval)`` s (:func:`~transrl_sumo.demand.departure_times`),
        split over the OD's paths by largest remainder of ``ratios[i]`` (one weight >= 0 per
        path, normalised here; every OD needs its own, controlled or not) and interleaved so
        the paths mix evenly in time (:mod:`transrl_sumo.actions`). Vehicle ``j`` of OD ``od``
        is named ``{od}.{k}.{j}``. Vehicles are handed to SUMO in order of departure (ties:
        scenario OD order), the order a route file would have, so a replay with the ``sumo``
        binary draws the same random vehicle parameters and reproduces the episode.

        With en-route guidance, an en-route OD's vehicles all depart on the prefix route
        (origin to decision edge) and ``ratios[i]`` apply to its vehicles reaching the
        decision edge during interval ``k`` (:mod:`transrl_sumo.sumo.guidance`).

        Returns:
            The ratios applied, per OD id (as given, as floats).

        Raises:
            ValueError: on a wrong number of ODs, paths or counts, a negative or fractional
                count, a negative or non-finite ratio, all-zero ratios for an OD with vehicles,
                or an interval outside the horizon or already begun.
        """
        ods, timing = self.scenario.ods, self.scenario.timing
        counts = np.asarray(counts)
        if counts.shape != (len(ods),) or len(ratios) != len(ods):
            raise ValueError(f"need one count and one ratio vector for each of the {len(ods)} "
                             f"ODs, got {counts.shape} counts and {len(ratios)} ratio vectors")
        if np.any(counts < 0) or np.any(counts != np.round(counts)):
            raise ValueError(f"vehicle counts must be non-negative integers, got {counts}")
        if not 0 <= k < timing.intervals:
            raise ValueError(f"interval {k} is outside 0..{timing.intervals - 1}")
        interval, guidance = timing.interval, self.guidance
        applied, batches = {}, []
        for i, od in enumerate(ods):
            n = int(counts[i])
            weights = _path_weights(od.id, od.n_paths, ratios[i], n)
            if guidance is not None and guidance.guides(i):
                guidance.set_ratios(i, k, weights)
                paths = np.full(n, PREFIX, dtype=np.int64)
            elif n:
                paths = interleave(largest_remainder(n, weights))
            else:
                paths = np.zeros(0, np.int64)
            departs = departure_times(n, k * interval, interval)
            batches += [(int(t), i, j, int(p))
                        for j, (t, p) in enumerate(zip(departs, paths, strict=True))]
            applied[od.id] = [float(r) for r in weights]
        batches.sort()
        self.add_vehicles(
            [ods[i].id for _, i, _, _ in batches],
            np.array([p for *_, p in batches], dtype=np.int64),
            np.array([t for t, *_ in batches], dtype=np.int64),
            [f"{k}.{j}" for _, _, j, _ in batches])
        return applied

    def add_vehicles(self, od_ids: list[str], path_indices: np.ndarray, departs: np.ndarray,
                     tags: list[str], depart_pos: str = "base") -> None:
        """Insert vehicles in the given order: vehicle i of OD ``od_ids[i]`` takes path
        ``path_indices[i]`` at ``departs[i]`` (s) and is named ``{od_ids[i]}.{tags[i]}``.
        Path :data:`~transrl_sumo.sumo.guidance.PREFIX` (en-route ODs only) departs on the
        prefix route and is guided at the OD's decision edge.

        Vehicles enter on the best lane at the highest safe speed (``departLane="best"``,
        ``departSpeed="max"``), at the start of the edge (SUMO's ``departPos`` ``depart_pos``:
        ``"base"``; the calibration's probes use ``"last"``, behind the last vehicle).
        """
        sim = self._require()
        cutoff = self.scenario.timing.cutoff
        if len(departs) and (departs.min() < self.now or departs.max() >= cutoff):
            raise ValueError("departures must lie between now and the cut-off")
        add, guidance, vehicle_type = sim.vehicle.add, self.guidance, self.vehicle_type
        od_index = {od.id: i for i, od in enumerate(self.scenario.ods)}
        rows = zip(od_ids, path_indices.tolist(), departs.tolist(), tags, strict=True)
        for od_id, p, t, tag in rows:
            vehicle, route = f"{od_id}.{tag}", route_id(od_id, p)
            add(vehicle, route, typeID=vehicle_type, depart=str(t), departLane="best",
                departPos=depart_pos, departSpeed="max")
            self._row[vehicle] = len(self.vehicles)
            self.vehicles.append((vehicle, route, t))
            if p == PREFIX and guidance is not None:  # to be guided at its decision edge
                guidance.expect(vehicle, od_index[od_id])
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
        sample = None if self._meso is None else self._meso.sample
        observe = None if self.guidance is None else self._guide
        interval = self.scenario.timing.interval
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
            if observe is not None:
                observe(sim, t)
            t += 1
            if sample is not None:
                sample(sim)
                if t % interval == 0:
                    self._meso.close_period(sim)
            if stop_when_done and ledger.arrived == ledger.scheduled and t > last_departure:
                break
        self.now = t

    def _guide(self, sim: Any, second: int) -> None:
        """En-route guidance after the step that executed ``second``; record the paths."""
        assert self.guidance is not None
        ods = self.scenario.ods
        for vehicle, od_index, path in self.guidance.observe(sim, second):
            row = self._row[vehicle]
            _, _, depart = self.vehicles[row]
            self.vehicles[row] = (vehicle, route_id(ods[od_index].id, path), depart)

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

        Micro: E1 loops at mid-length of every lane; speed is the count-weighted mean over
        lanes. When no vehicle passed: the link's speed limit if the link is empty (free
        flow), 0 if vehicles are on it (a standing queue). Meso: see :class:`_MesoReadings`.
        """
        sim = self._require()
        if self._meso is not None:
            return self._meso.last_flows.copy(), self._meso.last_speeds.copy()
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
        so the raw ``sumo`` binary can replay exactly the same demand (benchmarks, debugging).

        With en-route guidance each vehicle is written with the path it was given (from the
        origin, assigned at departure; the prefix route if it never reached its decision
        edge): the same paths, but not an exact replay (vehicles choose lanes upstream of the
        decision edge for their final path)."""
        lines = ["<routes>"]
        for od in self.scenario.ods:
            for p, edges in enumerate(od.paths):
                lines.append(f"  <route id={quoteattr(route_id(od.id, p))} "
                             f"edges={quoteattr(' '.join(edges))}/>")
        for route, edges in prefix_routes(self.scenario).items():
            lines.append(f"  <route id={quoteattr(route)} edges={quoteattr(' '.join(edges))}/>")
        kind = self.scenario.vehicle
        typed = ""
        if not kind.is_default:
            attributes = " ".join(f'{sumo}="{getattr(kind, name):g}"'
                                  for name, (sumo, *_) in VEHICLE_KEYS.items())
            lines.insert(1, f"  <vType id=\"{SCENARIO_VEHICLE_TYPE}\" {attributes}/>")
            typed = f' type="{SCENARIO_VEHICLE_TYPE}"'
        for vehicle, route, depart in sorted(self.vehicles, key=lambda v: v[2]):  # stable
            lines.append(f"  <vehicle id={quoteattr(vehicle)} route={quoteattr(route)}{typed} "
                         f"depart=\"{depart}\" departLane=\"best\" departSpeed=\"max\"/>")
        lines.append("</routes>")
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")

    @property
    def detector_file(self) -> Path | None:
        """The additional file defining the E1 loops of the observed links (in meso one loop
        per link, never reset; None without observed links); it exists until :meth:`close`."""
        self._create_workdir()
        return self._detector_file

    def vehicles_in_network(self) -> int:
        """Vehicles currently driving (inserted and not arrived)."""
        return int(self._require().vehicle.getIDCount())

    def vehicles_by_route(self, links: Sequence[str]) -> dict[str, int]:
        """Vehicles now on any of ``links``, per route id (:func:`route_id`); read-only.

        A vehicle waiting to be inserted (scheduled before now, not yet in the network: the
        insertion backlog) counts as on its departure edge. The route is the one recorded in
        :attr:`vehicles` (with en-route guidance: ``{od}/prefix`` until the vehicle is
        guided).
        """
        sim = self._require()
        wanted = set(links)
        ids = [v for link in wanted for v in sim.edge.getLastStepVehicleIDs(link)]
        ids += [v for v in sim.simulation.getPendingVehicles()
                if sim.vehicle.getRoute(v)[0] in wanted]
        counts: dict[str, int] = {}
        for vehicle in ids:
            route = self.vehicles[self._row[vehicle]][1]
            counts[route] = counts.get(route, 0) + 1
        return counts

    def _require(self) -> Any:
        if self._sim is None:
            raise SimulationError("the SUMO session is not running (call start first)")
        return self._sim
