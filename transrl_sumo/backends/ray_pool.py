"""Work on a Ray cluster: a pool of actors for many small tasks (evaluation episodes) and
one task per call for long jobs (the training runs of a sweep).

* :func:`run_on_actors`: ``workers`` actors, each built once (its SUMO env and policies), run
  the tasks one at a time; a result is handed back as soon as it is done. An actor that dies is
  replaced and only its current task runs again.
* :func:`run_tasks`: each call a Ray task of its own (``max_calls=1``: a fresh process per call,
  since libsumo holds one simulation per process), with its CPUs declared; Ray runs a task
  again if its node dies (``max_retries``), and a training run resumes from its checkpoint
  there. A one-line error of the package raised in a task is raised here as itself.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

from transrl_sumo.backends.actor import Actor
from transrl_sumo.backends.config import Backend, connect, own_error
from transrl_sumo.errors import SimulationError

log = logging.getLogger(__name__)

#: Seconds between two looks at a sweep's progress.
POLL_S = 1.0
#: Times Ray runs a sweep task again after its node or process died.
TASK_RETRIES = 3


def run_on_actors(backend: Backend, factory: Callable[..., Any], args: tuple,
                  tasks: Sequence[Any], workers: int, on_result: Callable[[int, Any], None],
                  max_restarts: int = 3, cpus: float = 1.0) -> None:
    """``factory(*args).run(task)`` for every task on ``workers`` actors of ``cpus`` CPUs;
    ``on_result(position, result)`` as each finishes (in any order).

    Raises:
        SimulationError: actors died more than ``max_restarts`` times (the results handed
            back until then stay with the caller).
    """
    if not tasks:
        return
    ray = connect(backend)
    actor_class = ray.remote(max_restarts=0)(Actor)

    def start() -> Any:
        return actor_class.options(num_cpus=cpus).remote(factory, *args)

    actors = [start() for _ in range(min(workers, len(tasks)))]
    queue = deque(enumerate(tasks))
    running: dict[Any, tuple[int, int, Any]] = {}

    def give(slot: int) -> None:
        if queue:
            position, task = queue.popleft()
            running[actors[slot].run.remote(task)] = (slot, position, task)

    restarts = 0
    try:
        for slot in range(len(actors)):
            give(slot)
        while running:
            [done], _ = ray.wait(list(running), num_returns=1)
            slot, position, task = running.pop(done)
            try:
                result = ray.get(done)
            except ray.exceptions.RayActorError:
                restarts += 1
                if restarts > max_restarts:
                    raise SimulationError(f"Ray workers died {restarts} times") from None
                log.warning("a Ray worker died: replaced, its episode runs again (restart %d "
                            "of %d)", restarts, max_restarts)
                ray.kill(actors[slot], no_restart=True)
                actors[slot] = start()
                queue.appendleft((position, task))
            except ray.exceptions.RayTaskError as exc:
                raise own_error(exc) from None
            else:
                on_result(position, result)
            give(slot)
    finally:
        for actor in actors:
            ray.kill(actor, no_restart=True)


class _Progress:
    """Episodes done per sweep task (the tasks report, the driver reads the sum)."""

    def __init__(self) -> None:
        self.done: dict[int, int] = {}

    def report(self, key: int, done: int) -> None:
        self.done[key] = done

    def total(self) -> int:
        return sum(self.done.values())


def _sweep_task(function: Callable[..., Any], key: int, counter: Any, *args: Any) -> Any:
    """Run ``function(*args, progress=...)`` reporting its episodes to ``counter``."""
    return function(*args, progress=lambda done: counter.report.remote(key, done))


def run_tasks(backend: Backend, function: Callable[..., Any], calls: Sequence[tuple],
              task_cpus: float, bundle_cpus: Sequence[float],
              progress: Callable[[int], None] | None = None) -> list[Any]:
    """``function(*call, progress=...)`` for every call, each a Ray task of ``task_cpus``
    CPUs in a placement group of its own of ``bundle_cpus[i]`` CPUs (one node), which also
    holds the actors the task starts (its SUMO workers): a task never waits for CPUs that
    other tasks hold, and the sweep runs as many calls at once as their bundles fit the
    cluster. Returns the results in the order of ``calls``. ``progress(episodes)`` gets the
    sum of the episodes the tasks have reported, about every :data:`POLL_S` seconds.

    Raises:
        TransRLError: the first task's own one-line error (the other tasks are cancelled).
    """
    if not calls:
        return []
    ray = connect(backend)
    from ray.util.placement_group import placement_group, remove_placement_group
    from ray.util.scheduling_strategies import PlacementGroupSchedulingStrategy

    counter = ray.remote(num_cpus=0)(_Progress).remote()
    remote = ray.remote(max_calls=1, max_retries=TASK_RETRIES)(_sweep_task)
    groups = [placement_group([{"CPU": cpus}], strategy="STRICT_PACK") for cpus in bundle_cpus]
    references = [
        remote.options(num_cpus=task_cpus, scheduling_strategy=PlacementGroupSchedulingStrategy(
            group, placement_group_capture_child_tasks=True)).remote(function, key, counter,
                                                                     *call)
        for key, (call, group) in enumerate(zip(calls, groups, strict=True))]
    group_of = dict(zip(references, groups, strict=True))
    pending = list(references)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=len(pending), timeout=POLL_S)
            for reference in ready:  # its CPUs go to the calls still waiting
                remove_placement_group(group_of.pop(reference))
            ray.get(ready)  # a task's error at once
            if progress is not None:
                progress(ray.get(counter.total.remote()))
        return [ray.get(reference) for reference in references]
    except ray.exceptions.RayTaskError as exc:
        raise own_error(exc) from None
    finally:
        for reference in pending:
            ray.cancel(reference, force=True)
        for group in group_of.values():
            remove_placement_group(group)
        ray.kill(counter, no_restart=True)
