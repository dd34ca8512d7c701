"""Read and strictly validate ``scenario.toml``; build the network; resolve path sets.

Every problem raises :class:`~transrl_sumo.errors.ScenarioError` naming the file and, where it
helps, the TOML key (``od[1].demand[3]: ...``). See README "Scenario format" for the schema.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from transrl_sumo.errors import ScenarioError
from transrl_sumo.scenario.build import build_network, find_sources
from transrl_sumo.scenario.model import (
    GUIDANCE_MODES,
    SIMULATION_MODES,
    VEHICLE_KEYS,
    GuidanceSettings,
    Incident,
    LinkModelParams,
    ODPair,
    RoadNetwork,
    Scenario,
    SimulationSettings,
    Timing,
    VehicleType,
    decision_edge_problem,
)
from transrl_sumo.scenario.network import read_network
from transrl_sumo.scenario.paths import (
    RoutingGraph,
    first_gap,
    k_shortest_paths,
    reachable,
    routing_graph,
)
from transrl_sumo.scenario.ue_baseline import attach_ue_baseline

SCENARIO_FILE = "scenario.toml"

_TOP_KEYS = {"name", "description", "timing", "reward", "od", "observe", "links", "incident",
             "simulation", "guidance", "movements", "vehicle"}
_TIMING_KEYS = {"interval", "intervals", "clearance"}
_REWARD_KEYS = {"scale"}
_OD_KEYS = {"id", "origin", "destination", "demand", "paths", "k", "max_overlap",
            "controlled", "baseline"}
_OBSERVE_KEYS = {"links"}
_LINK_KEYS = {"capacity", "jam_density", "free_flow_speed", "discharge_capacity"}
_MOVEMENT_KEYS = {"from", "to", "capacity", "weight"}
_INCIDENT_KEYS = {"id", "link", "start", "end", "lanes_closed", "speed"}
_SIMULATION_KEYS = {"mode", "meso_edge_length", "meso_junction_control", "meso_lane_queue",
                    "meso_tau_ff", "meso_tau_fj", "meso_tau_jf", "meso_tau_jj"}
_GUIDANCE_KEYS = {"mode"}

# Bounds on the numbers of scenario.toml and the network (each message names its bound).
# They keep a typo (an extra zero, a unit mix-up) from being accepted silently or from
# asking for arrays that cannot be allocated.
#: Longest episode, horizon + clearance, s (7 days).
MAX_EPISODE_S = 7 * 24 * 3600
#: Largest mean demand of one OD in one interval, veh/h (about 50 lanes' worth).
MAX_DEMAND_VEH_H = 100_000.0
#: Largest reward scale N (r_t = (F_t - Fbar_t) / N, see transrl_sumo.sumo.reward), veh.
MAX_REWARD_SCALE = 1e6
#: Most paths per OD (given as ``paths`` or as ``k``).
MAX_PATHS = 20
#: Largest link capacity (and discharge capacity), veh/h/lane; a freeway lane carries ~2400.
MAX_CAPACITY_VEH_H_LANE = 5000.0
#: Bounds of a movement's merge weight (supply of the outgoing link one of its vehicles uses).
MIN_MERGE_WEIGHT = 0.1
MAX_MERGE_WEIGHT = 10.0
#: Largest jam density, veh/km/lane (2 m per vehicle; cars need about 7 m).
MAX_JAM_DENSITY_VEH_KM_LANE = 500.0
#: Range of edge speed limits in the network and of ``free_flow_speed``, m/s (3.6-360 km/h).
MIN_SPEED_M_S, MAX_SPEED_M_S = 1.0, 100.0
#: Range of the mesoscopic segment length ``simulation.meso_edge_length``, m.
MIN_MESO_EDGE_M, MAX_MESO_EDGE_M = 10.0, 10_000.0
#: Range of the meso headways ``simulation.meso_tau_*``, s (36 000 to 360 veh/h per lane).
MIN_MESO_TAU_S, MAX_MESO_TAU_S = 0.1, 10.0


class _Reader:
    """Typed access to one TOML table, raising ScenarioError with the key path on mistakes."""

    def __init__(self, file: Path, table: Any, where: str, allowed: set[str]) -> None:
        self.file = file
        self.where = where
        if not isinstance(table, dict):
            self.fail(f"{where or 'top level'} must be a table")
        unknown = sorted(set(table) - allowed)
        if unknown:
            prefix = f"{where}: " if where else ""
            self.fail(f"{prefix}unknown key {unknown[0]!r} (allowed: {', '.join(sorted(allowed))})")
        self.table: dict[str, Any] = table

    def fail(self, problem: str) -> None:
        raise ScenarioError(self.file, problem)

    def key(self, name: str) -> str:
        return f"{self.where}.{name}" if self.where else name

    def has(self, name: str) -> bool:
        return name in self.table

    def raw(self, name: str, default: Any = ...) -> Any:
        if name not in self.table:
            if default is ...:
                self.fail(f"missing key {self.key(name)!r}")
            return default
        return self.table[name]

    def string(self, name: str, default: Any = ...) -> str:
        value = self.raw(name, default)
        if not isinstance(value, str) or not value:
            self.fail(f"{self.key(name)} must be a non-empty string")
        return value

    def boolean(self, name: str, default: Any = ...) -> bool:
        value = self.raw(name, default)
        if not isinstance(value, bool):
            self.fail(f"{self.key(name)} must be true or false")
        return value

    def number(self, name: str, default: Any = ..., *, positive: bool = False,
               nonnegative: bool = False, maximum: float | None = None,
               unit: str = "") -> float:
        value = self.raw(name, default)
        return _check_number(self, self.key(name), value, positive, nonnegative, maximum, unit)

    def integer(self, name: str, default: Any = ..., *, positive: bool = False,
                nonnegative: bool = False, maximum: float | None = None,
                unit: str = "") -> int:
        value = self.raw(name, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"{self.key(name)} must be an integer")
        _check_number(self, self.key(name), value, positive, nonnegative, maximum, unit)
        return value

    def numbers(self, name: str, default: Any = ..., *, nonnegative: bool = False,
                maximum: float | None = None, unit: str = "") -> list[float]:
        value = self.raw(name, default)
        if not isinstance(value, list) or not value:
            self.fail(f"{self.key(name)} must be a non-empty list of numbers")
        return [_check_number(self, f"{self.key(name)}[{i}]", v, False, nonnegative, maximum,
                              unit)
                for i, v in enumerate(value)]

    def strings(self, name: str, default: Any = ...) -> list[str]:
        value = self.raw(name, default)
        if not isinstance(value, list) or not all(isinstance(v, str) and v for v in value):
            self.fail(f"{self.key(name)} must be a list of edge ids (strings)")
        return value


def _check_number(reader: _Reader, key: str, value: Any, positive: bool,
                  nonnegative: bool, maximum: float | None = None, unit: str = "") -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        reader.fail(f"{key} must be a number, got {value!r}")
    if not math.isfinite(value):
        reader.fail(f"{key} must be finite, got {value!r}")
    if positive and value <= 0:
        reader.fail(f"{key} must be positive, got {value!r}")
    if nonnegative and value < 0:
        reader.fail(f"{key} must not be negative, got {value!r}")
    if maximum is not None and value > maximum:
        reader.fail(f"{key} must be at most {maximum:g}{unit}, got {value:g}")
    return float(value)


def _check_range(reader: _Reader, key: str, value: float, low: float, high: float,
                 unit: str, what: str = "") -> None:
    """Fail unless ``low <= value <= high``; ``what`` explains where the bound comes from."""
    if not low <= value <= high:
        reader.fail(f"{key} must be in [{low:g}, {high:g}]{unit}{what}, got {value:g}")


def read_scenario_toml(file: Path) -> dict:
    """The parsed ``scenario.toml`` (no validation of its content).

    Raises:
        ScenarioError: if the file cannot be read, is not UTF-8 or not valid TOML.
    """
    try:
        return tomllib.loads(file.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(file, f"invalid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(file, "not UTF-8 text") from None
    except OSError as exc:
        raise ScenarioError(file, f"cannot read it ({exc.strerror or exc})") from None


def load_scenario(directory: Path | str, *, calibration: bool = True) -> Scenario:
    """Load the scenario in ``directory`` (building its network on first use).

    ``calibration=False`` ignores the scenario's calibration file (neither read nor checked;
    :attr:`Scenario.calibration_file` is None): for ``transrl-sumo calibrate``, which measures
    anew and replaces it, so an invalid old file cannot block its own repair.

    Raises:
        ScenarioError: on any invalid or inconsistent input (with ``calibration``, an invalid
            calibration file too).
    """
    directory = Path(directory)
    file = directory / SCENARIO_FILE
    if not directory.is_dir():
        raise ScenarioError(directory, "not a scenario directory (no such directory)")
    if not file.is_file():
        raise ScenarioError(file, "missing scenario.toml")
    data = read_scenario_toml(file)
    top = _Reader(file, data, "", _TOP_KEYS)
    timing = _read_timing(_Reader(file, top.raw("timing"), "timing", _TIMING_KEYS))
    reward = _Reader(file, top.raw("reward", {}), "reward", _REWARD_KEYS)
    reward_scale = (reward.number("scale", positive=True, maximum=MAX_REWARD_SCALE, unit=" veh")
                    if reward.has("scale") else None)  # None: the rule of sumo.reward
    simulation = _read_simulation(_Reader(file, top.raw("simulation", {}), "simulation",
                                          _SIMULATION_KEYS))
    vehicle = _read_vehicle(_Reader(file, top.raw("vehicle", {}), "vehicle", set(VEHICLE_KEYS)))
    guidance_reader = _Reader(file, top.raw("guidance", {}), "guidance", _GUIDANCE_KEYS)
    guidance = _read_guidance(guidance_reader)

    sources = find_sources(directory)
    network = read_network(build_network(sources))
    _check_edge_speeds(sources.edges, network)

    od_tables = top.raw("od")
    if not isinstance(od_tables, list) or not od_tables:
        top.fail("at least one [[od]] table is required")
    routing = routing_graph(network)  # shared by the ODs given as k (its search caches)
    ods = tuple(_read_od(_Reader(file, t, f"od[{i}]", _OD_KEYS), network, routing, timing)
                for i, t in enumerate(od_tables))
    ids = [od.id for od in ods]
    duplicates = sorted({i for i in ids if ids.count(i) > 1})
    if duplicates:
        top.fail(f"duplicate od id {duplicates[0]!r}")
    ods, ue_baseline_file = attach_ue_baseline(file, ods, timing.intervals)
    problem = decision_edge_problem(network, ods, guidance)
    if problem is not None:
        guidance_reader.fail(f"guidance.mode = \"en-route\": {problem}")

    observe = _Reader(file, top.raw("observe", {}), "observe", _OBSERVE_KEYS)
    observed = tuple(observe.strings("links", []))
    for i, link in enumerate(observed):
        if link not in network.edges:
            observe.fail(f"observe.links[{i}]: unknown edge {link!r}")
    if len(set(observed)) != len(observed):
        observe.fail("observe.links lists an edge twice")

    link_params = read_link_tables(file, top, network)
    movement_params, movement_weights = read_movement_tables(
        file, top.raw("movements", []), network)
    calibration_file = None
    if calibration:
        from transrl_sumo.scenario.calibration_file import apply_calibration  # (imports this)
        link_params, movement_params, movement_weights, calibration_file = apply_calibration(
            directory, sources, simulation, network, link_params, movement_params,
            movement_weights)

    incident_tables = top.raw("incident", [])
    if not isinstance(incident_tables, list):
        top.fail("incident must be an array of tables ([[incident]])")
    incidents = tuple(
        _read_incident(_Reader(file, t, f"incident[{i}]", _INCIDENT_KEYS), network, timing)
        for i, t in enumerate(incident_tables))
    incident_ids = [inc.id for inc in incidents]
    if len(set(incident_ids)) != len(incident_ids):
        top.fail("duplicate incident id")

    return Scenario(
        name=top.string("name", directory.name),
        description=top.string("description", directory.name) if top.has("description")
        else "",
        directory=directory,
        timing=timing,
        reward_scale=reward_scale,
        network=network,
        ods=ods,
        observed_links=observed,
        link_params=link_params,
        movement_params=movement_params,
        movement_weights=movement_weights,
        incidents=incidents,
        simulation=simulation,
        vehicle=vehicle,
        guidance=guidance,
        ue_baseline_file=ue_baseline_file,
        calibration_file=calibration_file,
    )


def _read_timing(reader: _Reader) -> Timing:
    limit = " s (7 days, the longest episode)"
    interval = reader.integer("interval", positive=True, maximum=MAX_EPISODE_S, unit=limit)
    intervals = reader.integer("intervals", positive=True, maximum=MAX_EPISODE_S)
    clearance = reader.integer("clearance", nonnegative=True, maximum=MAX_EPISODE_S, unit=limit)
    timing = Timing(interval=interval, intervals=intervals, clearance=clearance)
    if timing.cutoff > MAX_EPISODE_S:
        reader.fail(f"timing: horizon (interval x intervals = {timing.horizon} s) + clearance "
                    f"({clearance} s) = {timing.cutoff} s exceeds {MAX_EPISODE_S} s (7 days, "
                    "the longest episode)")
    return timing


def _read_simulation(reader: _Reader) -> SimulationSettings:
    """``[simulation]``: the truth simulator's mode and, in meso, its model options."""
    mode = reader.raw("mode", "micro")
    if mode not in SIMULATION_MODES:
        reader.fail(f"simulation.mode must be {' or '.join(map(repr, SIMULATION_MODES))}, "
                    f"got {mode!r}")
    default = SimulationSettings()
    meso_keys = sorted(k for k in reader.table if k.startswith("meso_"))
    if mode != "meso" and meso_keys:
        reader.fail(f"simulation.{meso_keys[0]} only applies with mode = \"meso\"")
    edge_length = reader.number("meso_edge_length", default.meso_edge_length, positive=True)
    _check_range(reader, "simulation.meso_edge_length", edge_length, MIN_MESO_EDGE_M,
                 MAX_MESO_EDGE_M, " m")
    taus = {}
    for name in ("meso_tau_ff", "meso_tau_fj", "meso_tau_jf", "meso_tau_jj"):
        taus[name] = reader.number(name, getattr(default, name), positive=True)
        _check_range(reader, f"simulation.{name}", taus[name], MIN_MESO_TAU_S, MAX_MESO_TAU_S,
                     " s")
    return SimulationSettings(
        mode=mode, meso_edge_length=edge_length,
        meso_junction_control=reader.boolean("meso_junction_control",
                                             default.meso_junction_control),
        meso_lane_queue=reader.boolean("meso_lane_queue", default.meso_lane_queue), **taus)


def _read_vehicle(reader: _Reader) -> VehicleType:
    """``[vehicle]``: the car SUMO inserts (SUMO's default car where a key is absent)."""
    default = VehicleType()
    values = {}
    for key, (_, low, high, unit) in VEHICLE_KEYS.items():
        values[key] = reader.number(key, getattr(default, key))
        _check_range(reader, f"vehicle.{key}", values[key], low, high, unit)
    return VehicleType(**values)


def _read_guidance(reader: _Reader) -> GuidanceSettings:
    """``[guidance]``: where path ratios take effect (departure or en route)."""
    mode = reader.raw("mode", GuidanceSettings().mode)
    if mode not in GUIDANCE_MODES:
        reader.fail(f"guidance.mode must be {' or '.join(map(repr, GUIDANCE_MODES))}, "
                    f"got {mode!r}")
    return GuidanceSettings(mode=mode)


def _check_edge_speeds(edges_file: Path, network: RoadNetwork) -> None:
    """Every edge's speed limit must lie in [MIN_SPEED_M_S, MAX_SPEED_M_S] (a speed of 0
    would make its free-flow time infinite)."""
    for edge in network.edges.values():
        if not MIN_SPEED_M_S <= edge.speed <= MAX_SPEED_M_S:
            raise ScenarioError(edges_file, f"edge {edge.id!r} has speed {edge.speed:g} m/s; "
                                f"edge speeds must be in [{MIN_SPEED_M_S:g}, "
                                f"{MAX_SPEED_M_S:g}] m/s")


def _read_link_number(reader: _Reader, name: str) -> float:
    """One CTM parameter of a [links.ID] table, within its bound."""
    if name in ("capacity", "discharge_capacity"):
        return reader.number(name, positive=True, maximum=MAX_CAPACITY_VEH_H_LANE,
                             unit=" veh/h/lane")
    if name == "jam_density":
        return reader.number(name, positive=True, maximum=MAX_JAM_DENSITY_VEH_KM_LANE,
                             unit=" veh/km/lane")
    value = reader.number(name, positive=True)  # free_flow_speed
    _check_range(reader, reader.key(name), value, MIN_SPEED_M_S, MAX_SPEED_M_S, " m/s")
    return value


def read_link_tables(file: Path, top: _Reader, network: RoadNetwork
                     ) -> dict[str, LinkModelParams]:
    """The ``[links.ID]`` tables of ``top`` (scenario.toml or calibration.toml), checked: a
    known edge, each number within its bound, discharge_capacity at most capacity."""
    links = top.raw("links", {})
    if not isinstance(links, dict):
        top.fail("links must be a table of per-link tables")
    link_params = {}
    for link, table in links.items():
        if link not in network.edges:
            top.fail(f"links.{link}: unknown edge {link!r}")
        reader = _Reader(file, table, f"links.{link}", _LINK_KEYS)
        link_params[link] = LinkModelParams(
            **{k: _read_link_number(reader, k) if reader.has(k) else None
               for k in sorted(_LINK_KEYS)})
        drop, cap = link_params[link].discharge_capacity, link_params[link].capacity
        if drop is not None and cap is not None and drop > cap:
            reader.fail(f"links.{link}: discharge_capacity ({drop:g}) must not exceed capacity "
                        f"({cap:g})")
    return link_params


def read_movements(file: Path, raw: Any, network: RoadNetwork) -> dict[tuple[str, str], float]:
    """The turn capacities of a ``[[movements]]`` array (:func:`read_movement_tables`)."""
    return read_movement_tables(file, raw, network)[0]


def read_movement_tables(file: Path, raw: Any, network: RoadNetwork
                         ) -> tuple[dict[tuple[str, str], float], dict[tuple[str, str], float]]:
    """The turn capacities and merge weights of a ``[[movements]]`` array (``raw``, as parsed
    from ``file``), each (from edge, to edge) -> value for the entries that give it:
    ``capacity``, veh/h, the most that movement passes, all its lanes together (at most
    :data:`MAX_CAPACITY_VEH_H_LANE` per lane of ``from``); ``weight``, the supply of ``to``
    one vehicle of the movement uses at the merge (:data:`MIN_MERGE_WEIGHT` to
    :data:`MAX_MERGE_WEIGHT`; 1 when not given). An entry gives at least one of them.

    Raises:
        ScenarioError: naming ``file`` and ``movements[i]``: not an array of tables, an unknown
            key or edge, a ``to`` that is not a successor of ``from``, a pair given twice, a
            capacity that is not a positive finite number or above its bound, a weight out of
            its bounds, neither given.
    """
    if not isinstance(raw, list):
        raise ScenarioError(file, "movements must be an array of tables ([[movements]])")
    movements: dict[tuple[str, str], float] = {}
    weights: dict[tuple[str, str], float] = {}
    first_seen: dict[tuple[str, str], int] = {}
    for i, table in enumerate(raw):
        reader = _Reader(file, table, f"movements[{i}]", _MOVEMENT_KEYS)
        source, target = reader.string("from"), reader.string("to")
        for key, edge in (("from", source), ("to", target)):
            if edge not in network.edges:
                reader.fail(f"{reader.key(key)}: unknown edge {edge!r}")
        successors = network.edges[source].successors
        if target not in successors:
            reader.fail(f"{reader.where}: {target!r} is not a successor of {source!r} "
                        f"(successors: {', '.join(successors) or 'none'})")
        if reader.raw("capacity", None) is None and reader.raw("weight", None) is None:
            reader.fail(f"{reader.where}: give a capacity (veh/h) or a weight (or both)")
        pair = (source, target)
        if pair in first_seen:
            reader.fail(f"{reader.where}: movement {source!r} -> {target!r} is already given "
                        f"in movements[{first_seen[pair]}]")
        first_seen[pair] = i
        lanes = network.edges[source].lanes
        if reader.raw("capacity", None) is not None:
            movements[pair] = reader.number(
                "capacity", positive=True, maximum=MAX_CAPACITY_VEH_H_LANE * lanes,
                unit=f" veh/h ({MAX_CAPACITY_VEH_H_LANE:g} veh/h/lane x {lanes} lane(s) of "
                f"{source!r})")
        if reader.raw("weight", None) is not None:
            weight = reader.number("weight", positive=True, maximum=MAX_MERGE_WEIGHT)
            if weight < MIN_MERGE_WEIGHT:
                reader.fail(f"{reader.key('weight')} must be at least {MIN_MERGE_WEIGHT:g}, "
                            f"got {weight!r}")
            weights[pair] = weight
    return movements, weights


def _read_od(reader: _Reader, network: RoadNetwork, routing: RoutingGraph,
             timing: Timing) -> ODPair:
    od_id = reader.string("id")
    where = f"{reader.where} ({od_id})"
    origin = reader.string("origin")
    destination = reader.string("destination")
    for role, edge in (("origin", origin), ("destination", destination)):
        if edge not in network.edges:
            reader.fail(f"{where}: {role} edge {edge!r} is not in the network")
    if origin == destination:
        reader.fail(f"{where}: origin and destination are the same edge {origin!r}")
    if not reachable(network, origin, destination):
        reader.fail(f"{where}: destination {destination!r} cannot be reached from {origin!r}")

    demand = reader.numbers("demand", nonnegative=True, maximum=MAX_DEMAND_VEH_H,
                            unit=" veh/h")
    if len(demand) != timing.intervals:
        reader.fail(f"{where}: demand has {len(demand)} values but timing.intervals is "
                    f"{timing.intervals} (one mean demand in veh/h per interval)")

    if reader.has("paths") == reader.has("k"):
        reader.fail(f"{where}: give exactly one of 'paths' (edge lists) or 'k' (k shortest)")
    if reader.has("paths"):
        raw_paths = reader.raw("paths")
        if not isinstance(raw_paths, list) or not raw_paths:
            reader.fail(f"{where}: paths must be a non-empty list of edge lists")
        if len(raw_paths) > MAX_PATHS:
            reader.fail(f"{where}: paths lists {len(raw_paths)} paths, at most {MAX_PATHS} "
                        "are allowed")
        paths = []
        for i, raw in enumerate(raw_paths):
            if not isinstance(raw, list) or not raw or not all(isinstance(e, str) for e in raw):
                reader.fail(f"{where}: paths[{i}] must be a non-empty list of edge ids")
            path = tuple(raw)
            problem = first_gap(network, path)
            if problem is None and (path[0] != origin or path[-1] != destination):
                problem = f"must start at {origin!r} and end at {destination!r}"
            if problem is not None:
                reader.fail(f"{where}: paths[{i}]: {problem}")
            if path in paths:
                reader.fail(f"{where}: paths[{i}] repeats an earlier path")
            paths.append(path)
        if reader.has("max_overlap"):
            reader.fail(f"{where}: max_overlap only applies with k")
    else:
        k = reader.integer("k", positive=True, maximum=MAX_PATHS, unit=" paths")
        max_overlap = reader.number("max_overlap", 0.9, positive=True)
        if max_overlap > 1:
            reader.fail(f"{where}: max_overlap must be in (0, 1]")
        paths = list(k_shortest_paths(network, origin, destination, k, max_overlap,
                                      routing=routing))
        if not paths:
            reader.fail(f"{where}: every path from {origin!r} to {destination!r} passes a "
                        "junction twice; give 'paths' (edge lists) instead of 'k'")

    controlled = reader.boolean("controlled", True)
    if reader.has("baseline"):
        baseline = reader.numbers("baseline", nonnegative=True)
        if len(baseline) != len(paths):
            reader.fail(f"{where}: baseline has {len(baseline)} ratios for {len(paths)} paths")
        if abs(sum(baseline) - 1.0) > 1e-6:
            reader.fail(f"{where}: baseline ratios must sum to 1, got {sum(baseline):g}")
    else:
        baseline = [1.0] + [0.0] * (len(paths) - 1)
    return ODPair(id=od_id, origin=origin, destination=destination, demand=tuple(demand),
                  paths=tuple(paths), controlled=controlled, baseline=tuple(baseline),
                  baseline_explicit=reader.has("baseline"))


def _read_incident(reader: _Reader, network: RoadNetwork, timing: Timing) -> Incident:
    incident_id = reader.string("id")
    where = f"{reader.where} ({incident_id})"
    link = reader.string("link")
    if link not in network.edges:
        reader.fail(f"{where}: unknown edge {link!r}")
    start = reader.number("start", nonnegative=True)
    end = reader.number("end", positive=True)
    if end <= start:
        reader.fail(f"{where}: end ({end:g} s) must be after start ({start:g} s)")
    if start >= timing.cutoff:
        reader.fail(f"{where}: starts after the episode cut-off ({timing.cutoff} s)")
    if end > timing.cutoff:
        reader.fail(f"{where}: end must be at most the episode cut-off ({timing.cutoff} s = "
                    f"horizon + clearance), got {end:g} s")
    lanes_closed = reader.integer("lanes_closed", 0, nonnegative=True)
    lanes = network.edges[link].lanes
    if lanes_closed >= lanes:
        reader.fail(f"{where}: lanes_closed must be less than the {lanes} lane(s) of {link!r} "
                    "(a full closure would trap vehicles)")
    limit = network.edges[link].speed
    speed = reader.number("speed", limit)
    if not 0 < speed <= limit:
        reader.fail(f"{where}: speed must be in (0, {limit:g}] m/s (the speed limit of "
                    f"{link!r}), got {speed:g}")
    return Incident(id=incident_id, link=link, start=start, end=end,
                    lanes_closed=lanes_closed, speed=speed)
