"""The calibration from start to end: plan the runs, run them (in parallel), estimate, write.

Per seed: one light-demand run (free-flow travel times of every used link) and one run per
group of non-interacting movement and merge probes
(:func:`~transrl_sumo.calibration.probes.colour`).
Runs go to ``workers`` processes (``forkserver``; one SUMO each), or run in this process with
one worker. The result depends only on the scenario, the SUMO version and the settings: the
same seeds give the same file, byte for byte.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import forkserver
from pathlib import Path
from typing import Any

from transrl_sumo.calibration.config import CalibrationConfig
from transrl_sumo.calibration.estimate import (
    SATURATION_MARGIN,
    WEIGHT_MARGIN,
    LinkEstimate,
    MergeEstimate,
    MovementEstimate,
    link_estimates,
    merge_estimate,
    movement_estimate,
)
from transrl_sumo.calibration.probes import (
    MERGE_RATE_SHARES,
    MergeProbe,
    MovementProbe,
    colour,
    light_routes,
    make_merge_probes,
    make_probes,
    path_movements,
    signal_cycles,
)
from transrl_sumo.calibration.simulate import run_light, run_probes
from transrl_sumo.calibration.write import calibration_text, check_out
from transrl_sumo.ctm.fundamental import LinkFD
from transrl_sumo.ctm.network import link_fundamental_diagram
from transrl_sumo.scenario.build import find_sources
from transrl_sumo.scenario.calibration_file import (
    default_location,
    measurement_key,
    write_calibration,
)
from transrl_sumo.scenario.load import load_scenario
from transrl_sumo.scenario.model import RoadNetwork, Scenario, SimulationSettings
from transrl_sumo.scenario.registry import scenario_directory


@dataclass(frozen=True)
class CalibrationPlan:
    """What a calibration will run.

    Attributes:
        scenario: the scenario calibrated.
        config: the settings.
        out: the file to write.
        probes: one per movement on the scenario's paths, one reference per link with
            movements, then the merge probes.
        groups: the probes run together (disjoint resources).
        light: the light-demand routes (route, index of the measured link).
    """

    scenario: Scenario
    config: CalibrationConfig
    out: Path
    probes: tuple[MovementProbe | MergeProbe, ...]
    groups: tuple[tuple[MovementProbe | MergeProbe, ...], ...]
    light: tuple[tuple[tuple[str, ...], int], ...]

    @property
    def runs(self) -> int:
        """SUMO runs: per seed, one per group and the light-demand run."""
        return len(self.config.seeds) * (len(self.groups) + 1)


@dataclass(frozen=True)
class CalibrationReport:
    """What a calibration did.

    Attributes:
        file: the file written.
        runs: SUMO runs; groups: probe groups (runs per seed besides the light run).
        movements: (i, j) -> estimate, every probed movement.
        merges: (minor, j) -> merge weight estimate, every probed minor movement of a merge.
        links: per used link, its estimate.
        seconds: wall time.
    """

    file: Path
    runs: int
    groups: int
    movements: dict[tuple[str, str], MovementEstimate]
    merges: dict[tuple[str, str], MergeEstimate]
    links: dict[str, LinkEstimate]
    seconds: float

    @property
    def saturated(self) -> int:
        """Movements whose capacity was written."""
        return sum(1 for m in self.movements.values() if m.saturated and m.flow > 0)


def plan_calibration(network: str | Path, config: CalibrationConfig,
                     out: Path | str | None = None, out_label: str = "--out") -> CalibrationPlan:
    """Check the inputs and plan the runs (nothing is simulated yet).

    Raises:
        UsageError: an unknown network, or an ``out`` that cannot be written (named
            ``out_label``).
        ScenarioError: an invalid scenario (its calibration file is not read: an invalid
            one does not block the calibration that replaces it).
    """
    directory = scenario_directory(network)
    path = None if out is None else check_out(out, out_label)
    # without its calibration file: measured anew, the old one (even an invalid one) replaced
    scenario = load_scenario(directory, calibration=False)
    if path is None:
        path = default_location(directory, find_sources(directory), scenario.simulation)
    movements = path_movements(scenario)
    cycles = signal_cycles(scenario.network, scenario.simulation)
    probes = make_probes(scenario.network, movements, cycles, config.window,
                         scenario.simulation.runs_signals)
    probes += make_merge_probes(scenario, movements, cycles, config.window,
                                scenario.simulation.runs_signals)
    return CalibrationPlan(scenario=scenario, config=config, out=path, probes=probes,
                           groups=colour(probes), light=light_routes(scenario))


# --------------------------------------------------------------------------- workers

_NETWORK: list[Any] = []  # per worker process: (network, simulation)


def _init_worker(network: RoadNetwork, simulation: SimulationSettings) -> None:
    _NETWORK[:] = [network, simulation]


def _task(task: tuple) -> Any:
    network, simulation = _NETWORK
    if task[0] == "light":
        _, routes, flow, span, seed = task
        return run_light(network, simulation, routes, flow, span, seed)
    _, probes, seed = task
    return run_probes(network, simulation, probes, seed)


def _tasks(plan: CalibrationPlan) -> list[tuple]:
    """Every run, the longest first (groups by simulated seconds x probes)."""
    config = plan.config
    tasks: list[tuple] = []
    for seed in config.seeds:
        tasks.append(("light", plan.light, config.light_flow, int(config.light_span), seed))
        tasks += [("probes", group, seed) for group in plan.groups]

    def size(task: tuple) -> float:
        if task[0] == "light":
            return (config.light_span + 600.0) * len(plan.light)
        return max(p.end for p in task[1]) * len(task[1])

    return sorted(tasks, key=lambda t: -size(t))


def _run_all(plan: CalibrationPlan, tasks: list[tuple],
             progress: Callable[[int], None] | None) -> list[Any]:
    """Every task's result, in task order; ``progress(runs done)`` after each run.

    With more than one worker, the pool is shut down before this returns or raises: on an
    error (a failed run, an interrupt, ``progress`` raising) the runs not started yet are
    cancelled and the running ones awaited, so no worker outlives the call; and the
    forkserver is stopped if this call started it (:func:`_forkserver_of_this_call`).
    """
    network, simulation = plan.scenario.network, plan.scenario.simulation
    results: list[Any] = [None] * len(tasks)
    if plan.config.workers == 1:
        _init_worker(network, simulation)
        for k, task in enumerate(tasks):
            results[k] = _task(task)
            if progress is not None:
                progress(k + 1)
        return results
    context = multiprocessing.get_context("forkserver")
    with _forkserver_of_this_call(context, [__name__]):
        pool = ProcessPoolExecutor(max_workers=min(plan.config.workers, len(tasks)),
                                   mp_context=context, initializer=_init_worker,
                                   initargs=(network, simulation))
        try:
            futures = {pool.submit(_task, task): k for k, task in enumerate(tasks)}
            for done, future in enumerate(as_completed(futures), start=1):
                results[futures[future]] = future.result()
                if progress is not None:
                    progress(done)
        except BaseException:
            pool.shutdown(wait=True, cancel_futures=True)
            raise
        pool.shutdown(wait=True)
    return results


@contextlib.contextmanager
def _forkserver_of_this_call(context: Any, preload: list[str]) -> Iterator[None]:
    """Run the block with ``context``'s forkserver (``preload`` imported by it if the block
    starts it) and stop the server afterwards if the block started it.

    multiprocessing keeps one forkserver per process from its first use until the process
    exits; without this, a calibration inside a long-lived process (the tests, a notebook)
    left it running, idle, after its pool was shut down, and later pools of that process
    (evaluate's, training's) forked from a server without their own preloads. A server that
    was running before is left alone (another pool of this process may use it). Stopping it
    needs multiprocessing's private ``ForkServer._stop`` (CPython 3.8+); where that is
    missing the server stays, as before. multiprocessing's resource tracker (a process it
    starts with the first forkserver, shared by every pool of the process) stays; it exits
    with this process.
    """
    server = getattr(forkserver, "_forkserver", None)
    was_running = getattr(server, "_forkserver_pid", None) is not None
    context.set_forkserver_preload(preload)  # effective only if the server starts here
    try:
        yield
    finally:
        stop = getattr(server, "_stop", None)
        if not was_running and stop is not None:
            stop()


# --------------------------------------------------------------------------- the whole


def run_calibration(plan: CalibrationPlan, progress: Callable[[int], None] | None = None
                    ) -> CalibrationReport:
    """Run the plan, estimate, write ``plan.out`` atomically; ``progress(runs done)``."""
    started = time.perf_counter()
    tasks = _tasks(plan)
    results = _run_all(plan, tasks, progress)
    readings: dict[tuple[str, ...], list] = {}
    times: dict[str, list[tuple[float, ...]]] = {}
    for seed in plan.config.seeds:  # seed order, whatever order the runs finished in
        for task, result in zip(tasks, results, strict=True):
            if task[-1] != seed:
                continue
            if task[0] == "light":
                for (route, index), ts in zip(plan.light, result, strict=True):
                    times.setdefault(route[index], []).append(ts)
            else:
                for probe, reading in zip(task[1], result, strict=True):
                    readings.setdefault(probe.key, []).append(reading)
    movements = {(p.from_link, p.to_link): movement_estimate(readings[p.key],
                                                             readings[(p.from_link,)])
                 for p in plan.probes if isinstance(p, MovementProbe) and p.to_link is not None}
    scenario = plan.scenario
    merges = _merge_estimates(plan, readings, movements)
    links = link_estimates(scenario.network, scenario.used_links, times,
                           {link: speed_floor(link_fundamental_diagram(scenario, link))
                            for link in scenario.used_links})
    write_calibration(plan.out, calibration_text(_metadata(plan), links, movements, merges))
    return CalibrationReport(file=plan.out, runs=len(tasks), groups=len(plan.groups),
                             movements=movements, merges=merges, links=links,
                             seconds=time.perf_counter() - started)


def speed_floor(fd: LinkFD) -> float:
    """m/s: the lowest free-flow speed calibrate writes for a link of diagram ``fd``, 2 Q / kj
    (w = v; :mod:`~transrl_sumo.calibration.estimate`)."""
    return 2.0 * fd.capacity / fd.jam_density


def _merge_estimates(plan: CalibrationPlan, readings: dict[tuple[str, ...], list],
                     movements: dict[tuple[str, str], MovementEstimate]
                     ) -> dict[tuple[str, str], MergeEstimate]:
    """Per minor movement of a merge, its weight from its probes' readings (the major's own
    movement probe gives its discharge alone; the CTM's fundamental diagram of the outgoing
    link, its supply)."""
    by_minor: dict[tuple[str, str, str], dict[float, list]] = {}
    for probe in plan.probes:
        if isinstance(probe, MergeProbe):
            by_minor.setdefault((probe.major, probe.minor, probe.to_link), {})[probe.rate] = \
                readings[probe.key]
    out = {}
    for (major, minor, j), per_rate in sorted(by_minor.items()):
        fd = link_fundamental_diagram(plan.scenario, j)
        supply = (fd.discharge if fd.discharge is not None else fd.capacity) * 3600.0
        out[(minor, j)] = merge_estimate(per_rate, supply, movements[(major, j)].flow)
    return out


def sumo_version() -> str:
    """Version of the installed SUMO wheels ("unknown" for a system SUMO)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-sumo")
    except PackageNotFoundError:
        return "unknown"


def _metadata(plan: CalibrationPlan) -> dict[str, Any]:
    """The ``[calibration]`` table: what was measured, how; nothing that varies by run."""
    scenario, config = plan.scenario, plan.config
    return {
        "network": scenario.name,
        "measured_for": measurement_key(find_sources(scenario.directory), scenario.simulation),
        "sumo": sumo_version(),
        "mode": scenario.simulation.mode,
        "seeds": list(config.seeds),
        "window_s": config.window,
        "light_flow_veh_h": config.light_flow,
        "light_span_s": config.light_span,
        "saturation_margin": SATURATION_MARGIN,
        "movements_probed": sum(1 for p in plan.probes
                                if isinstance(p, MovementProbe) and p.to_link is not None),
        "merge_probes": sum(1 for p in plan.probes if isinstance(p, MergeProbe)),
        "merge_rate_shares": list(MERGE_RATE_SHARES),
        "weight_margin": WEIGHT_MARGIN,
        "probe_groups": len(plan.groups),
        "runs": plan.runs,
    }
