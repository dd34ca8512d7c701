"""Run routing policies for whole episodes on the SUMO environment."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass

import numpy as np

from transrl_sumo.policies.base import RoutingPolicy
from transrl_sumo.settings import MAX_EPISODES, check_seed_span, seed_setting, setting, validate
from transrl_sumo.sumo.env import RoutingEnv, guidance_setting, sumo_mode_setting


@dataclass(frozen=True)
class SimulateConfig:
    """Episodes of one policy (``transrl-sumo simulate``; the environment is
    :class:`~transrl_sumo.sumo.env.EnvConfig`). ``sumo_mode`` and ``guidance`` override the
    scenario's own settings (None keeps them: :func:`~transrl_sumo.sumo.env.simulated_scenario`).
    """

    policy: str = setting("shortest", help="the policy: shortest, constant:R1,R2,..., pre-dso, "
                          "dso, ue, ue-ctm, so-sumo or PATH/model.zip", metavar="P")
    episodes: int = setting(1, help="episodes to run", low=1, high=MAX_EPISODES)
    seed: int = seed_setting(0, help="seed of the first episode (then seed + 1, ...)")
    sumo_mode: str | None = sumo_mode_setting()
    guidance: str | None = guidance_setting()

    def __post_init__(self) -> None:
        validate(self)
        check_seed_span(SimulateConfig, self.seed, self.episodes)

    @property
    def seeds(self) -> list[int]:
        """The episode seeds ``seed, seed + 1, ...``."""
        return [self.seed + i for i in range(self.episodes)]


@dataclass(frozen=True)
class EpisodeResult:
    """Outcome of one episode.

    Attributes:
        policy: policy name.
        episode: index within the run (0, 1, ...).
        seed: episode seed (demand and SUMO).
        ttt: total travel time, veh·s (scheduled departure to arrival or cut-off).
        vehicles: vehicles scheduled.
        arrived: vehicles arrived by the end.
        pending_at_end: vehicles never inserted by the cut-off.
        in_system_at_end: vehicles not arrived at the end (pending included).
        teleports: SUMO teleports.
        end_time: simulated seconds.
        wall_seconds: wall-clock time of the episode, s.
        first_path_ratio: per interval, the ratio applied to the first path of the first
            controlled OD (for plots of policy evolution).
    """

    policy: str
    episode: int
    seed: int
    ttt: float
    vehicles: int
    arrived: int
    pending_at_end: int
    in_system_at_end: int
    teleports: int
    end_time: int
    wall_seconds: float
    first_path_ratio: tuple[float, ...] = ()

    def as_dict(self) -> dict:
        """The scalar fields (for CSV and JSON output)."""
        row = asdict(self)
        row.pop("first_path_ratio")
        return row


def run_episode(env: RoutingEnv, policy: RoutingPolicy, seed: int, episode: int = 0,
                mean_demand: bool = False) -> EpisodeResult:
    """Run one episode of ``policy`` with episode seed ``seed``.

    A reference policy that reads SUMO's true state (``dp``) defines ``observe_state(env)``;
    it is called with the live env before every interval's ``ratios``.
    """
    started = time.perf_counter()
    options = {"demand": "mean"} if mean_demand else None
    observation, info = env.reset(seed=seed, options=options)
    policy.reset(env.scenario, info)
    observe_state = getattr(policy, "observe_state", None)
    done = False
    interval = 0
    while not done:
        if observe_state is not None:
            observe_state(env)
        action = env.action_map.to_action(policy.ratios(interval, observation))
        observation, _, terminated, truncated, info = env.step(action)
        done = terminated or truncated
        interval += 1
    return EpisodeResult(
        policy=policy.name, episode=episode, seed=seed, ttt=float(info["ttt"]),
        vehicles=int(info["vehicles"]), arrived=int(info["arrived"]),
        pending_at_end=int(info["pending_at_end"]),
        in_system_at_end=int(info["in_system_at_end"]), teleports=int(info["teleports"]),
        end_time=int(info["end_time"]), wall_seconds=time.perf_counter() - started,
        first_path_ratio=tuple(first_path_ratios(env, info)))


def first_path_ratios(env: RoutingEnv, info: dict) -> list[float]:
    """Ratio of the first path of the first controlled OD in every interval of an episode."""
    controlled = env.scenario.controlled_ods
    if not controlled:
        return []
    od = controlled[0].id
    return [float(r[od][0]) for r in info["ratios_per_interval"]]


def run_episodes(env: RoutingEnv, policy: RoutingPolicy, seeds: list[int],
                 on_episode: Callable[[EpisodeResult], None] | None = None,
                 ) -> Iterator[EpisodeResult]:
    """Run one episode per seed, yielding each result as it finishes."""
    for index, seed in enumerate(seeds):
        result = run_episode(env, policy, seed, index)
        if on_episode is not None:
            on_episode(result)
        yield result


@dataclass(frozen=True)
class Summary:
    """Mean and sample standard deviation of TTT over episodes (veh·s)."""

    episodes: int
    mean_ttt: float
    sd_ttt: float


def summarise(results: list[EpisodeResult]) -> Summary:
    ttt = np.array([r.ttt for r in results], dtype=float)
    sd = float(ttt.std(ddof=1)) if len(ttt) > 1 else 0.0
    return Summary(episodes=len(ttt), mean_ttt=float(ttt.mean()), sd_ttt=sd)
