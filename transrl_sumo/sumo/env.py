"""Gymnasium environment: route guidance for the controlled ODs, SUMO as the true system.

One step = one control interval. Before simulating interval t the action sets the path ratios
of every controlled OD for the vehicles *departing* in t (uncontrolled ODs keep their baseline
ratios of t, :meth:`ODPair.baseline_at`: the stored UE baseline's if any); vehicles are
split by largest remainder and inserted with their route
(:mod:`transrl_sumo.actions`). With en-route guidance (``[guidance] mode = "en-route"``) the
ratios of interval t apply instead to a controlled OD's vehicles reaching its decision edge
during t, where they are rerouted with ``setRoute`` (:mod:`transrl_sumo.sumo.guidance`); ODs
whose paths split at the origin keep departure assignment. The last step also runs the
clearance period, interval by
interval, until every vehicle arrived or the cut-off (``horizon + clearance``) is reached;
``terminated`` is then True. An episode always has exactly ``scenario.timing.intervals`` steps.

Observation (Box, float32, shape ``1 + 2 L`` for L observed links), all clipped to [0, 2]:
    ``[t / intervals, f_1/(lanes_1 * 1800 veh/h), ..., f_L/(...), v_1/vmax_1, ..., v_L/vmax_L]``
with f the flow (veh/h) and v the mean speed (m/s) of each observed link over the last
interval (see :meth:`SumoSession.detector_readings`): in micro from E1 loops on every lane at
mid-length, in meso (``[simulation] mode = "meso"``) the vehicles counted by SUMO's meso loop at
mid-length and the link's space-mean speed. Same shape, units and scales in both modes.

Action (Box [0, 1], float32): concatenated stick-breaking fractions of the controlled ODs
(:class:`transrl_sumo.actions.ActionMap`). Values outside [0, 1] are clipped; NaN/inf raise.

Reward: ``"arrivals"`` (default, the paper's ``(F_t - Fbar_t)/N`` with F_t the vehicles finished
by the end of interval t, the clearance's interval ends folded into the last step,
:mod:`.reward`) or ``"neg-ttt"``: ``-TTT_t / (N * interval)``, TTT_t the veh·s accrued during the
step (the last one: with the clearance). N is :func:`.reward.reward_scale`, Fbar
``EnvConfig.reward_baseline``. Either way the undiscounted return covers the whole episode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import gymnasium as gym
import numpy as np

from transrl_sumo.actions import ActionMap
from transrl_sumo.demand import DemandRealisation, beta_setting, realise_demand
from transrl_sumo.errors import UsageError
from transrl_sumo.scenario.model import GUIDANCE_MODES, SIMULATION_MODES, Scenario
from transrl_sumo.scenario.registry import resolve_scenario
from transrl_sumo.settings import SettingError, distinct_names, setting, validate
from transrl_sumo.sumo.options import SumoOptions
from transrl_sumo.sumo.reward import (
    baseline_problem,
    check_baseline,
    interval_ends,
    reward_scale,
    step_rewards,
)
from transrl_sumo.sumo.session import SumoSession

#: Flow normalisation, veh/h per lane (about a lane's capacity in SUMO's default car model).
FLOW_SCALE_PER_LANE = 1800.0
OBSERVATION_HIGH = 2.0


def incidents_setting() -> Any:
    """The ``incidents`` field of a configuration: names of the scenario's incidents to apply
    in SUMO (``--incident NAME``, repeatable; none by default)."""
    return setting((), help="apply the scenario's incident NAME in SUMO (repeatable)",
                   check=distinct_names, metavar="NAME", repeat=True)


def sumo_mode_setting() -> Any:
    """The ``sumo_mode`` field of a configuration (``--sumo-mode``): SUMO's model, ``"micro"``
    or ``"meso"``; None (default) = the scenario's ``[simulation] mode``
    (:meth:`~transrl_sumo.scenario.model.Scenario.with_mode`)."""
    return setting(None, help="SUMO's model, microscopic or mesoscopic (default: the "
                   "scenario's [simulation] mode, micro if it has none)",
                   choices=SIMULATION_MODES, optional=True)


def guidance_setting() -> Any:
    """The ``guidance`` field of a configuration (``--guidance``): ``"departure"`` or
    ``"en-route"``; None (default) = the scenario's ``[guidance] mode``
    (:meth:`~transrl_sumo.scenario.model.Scenario.with_guidance`)."""
    return setting(None, help="where path ratios apply: at departure, or en route at each "
                   "controlled OD's decision edge (default: the scenario's [guidance] mode, "
                   "departure if it has none)", choices=GUIDANCE_MODES, optional=True)


def simulated_scenario(scenario: Scenario, sumo_mode: str | None,
                       guidance: str | None) -> Scenario:
    """``scenario`` as SUMO simulates it with these overrides (None keeps its own setting).

    Raises:
        UsageError: (one line) when en-route guidance cannot watch a decision edge.
    """
    return scenario.with_mode(sumo_mode).with_guidance(guidance)


def own_settings_as_none(scenario: Scenario, sumo_mode: str | None,
                         guidance: str | None) -> tuple[str | None, str | None]:
    """``(sumo_mode, guidance)`` with a value equal to ``scenario``'s own setting replaced by
    None: what a run records (None = the scenario's own, as before these overrides existed),
    so that giving a scenario's own mode is the same run as giving none."""
    return (None if sumo_mode == scenario.simulation.mode else sumo_mode,
            None if guidance == scenario.guidance.mode else guidance)


@dataclass(frozen=True)
class EnvConfig:
    """Environment settings (one source of truth for defaults and bounds).

    Attributes:
        beta: demand coefficient of variation (SD = beta * mean), in [0, 1].
        reward: ``"arrivals"`` (paper) or ``"neg-ttt"``.
        reward_baseline: Fbar, vehicles finished by each interval end (horizon and clearance,
            :func:`~transrl_sumo.sumo.reward.interval_ends`), one stationary vector shared by
            every worker of a run; None = zeros.
        incidents: ids of the scenario's incidents to apply (none by default).
        sumo: how SUMO runs (teleports, passthrough options, GUI).
    """

    beta: float = beta_setting()
    reward: Literal["arrivals", "neg-ttt"] = setting(
        "arrivals", help="reward: arrivals (the paper's (F_t - Fbar_t)/N) or neg-ttt",
        choices=("arrivals", "neg-ttt"))
    reward_baseline: tuple[float, ...] | None = setting(
        None, help="Fbar: vehicles finished by each interval end (horizon and clearance)",
        check=baseline_problem)
    incidents: tuple[str, ...] = incidents_setting()
    sumo: SumoOptions = SumoOptions()

    def __post_init__(self) -> None:
        validate(self)

    def check_scenario(self, scenario: Scenario) -> None:
        """Raise :class:`SettingError` (field ``incidents``) if the scenario lacks one of them,
        (field ``reward_baseline``) if the baseline does not fit the scenario's interval ends."""
        problem = incident_problem(scenario, self.incidents)
        if problem is not None:
            raise SettingError(EnvConfig, "incidents", problem)
        problem = check_baseline(self.reward_baseline, scenario.timing)
        if problem is not None:
            raise SettingError(EnvConfig, "reward_baseline", problem)


def incident_problem(scenario: Scenario, names: tuple[str, ...]) -> str | None:
    """None if ``scenario`` has every incident named, else the problem in words."""
    known = {incident.id: incident for incident in scenario.incidents}
    simulation = scenario.simulation
    for name in names:
        if name not in known:
            return (f"names unknown incident {name!r} (scenario {scenario.name!r} has: "
                    f"{', '.join(sorted(known)) or 'none'})")
        if simulation.meso and not simulation.meso_lane_queue and known[name].lanes_closed:
            return (f"incident {name!r} closes lanes, which SUMO's meso model ignores without "
                    "lane queues: set [simulation] meso_lane_queue = true in scenario.toml")
    return None


class RoutingEnv(gym.Env):
    """System-optimal routing on a scenario, simulated by SUMO (see module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | str, config: EnvConfig | None = None,
                 **config_kwargs: Any) -> None:
        super().__init__()
        self.scenario = scenario if isinstance(scenario, Scenario) else resolve_scenario(scenario)
        if config is not None and config_kwargs:
            raise TypeError("pass either config or keyword settings, not both")
        self.config = config or EnvConfig(**config_kwargs)
        self.action_map = ActionMap(self.scenario.controlled_ods)
        if self.action_map.size == 0:
            raise UsageError(f"scenario {self.scenario.name!r} has no controlled OD with more "
                             "than one path: there is nothing to decide")
        try:
            self._incidents = tuple(self.scenario.incident(i) for i in self.config.incidents)
        except KeyError as exc:
            known = ", ".join(i.id for i in self.scenario.incidents) or "none"
            raise UsageError(f"unknown incident {exc.args[0]!r} (scenario has: {known})") from None
        problem = incident_problem(self.scenario, self.config.incidents)
        if problem is not None:
            raise SettingError(EnvConfig, "incidents", problem)
        n_obs = 1 + 2 * len(self.scenario.observed_links)
        self.observation_space = gym.spaces.Box(0.0, OBSERVATION_HIGH, (n_obs,), np.float32)
        self.action_space = gym.spaces.Box(0.0, 1.0, (self.action_map.size,), np.float32)
        problem = check_baseline(self.config.reward_baseline, self.scenario.timing)
        if problem is not None:
            raise SettingError(EnvConfig, "reward_baseline", problem)
        self._ends = interval_ends(self.scenario.timing)
        self.reward_scale = reward_scale(self.scenario)
        self._baseline = np.asarray(self.config.reward_baseline or np.zeros(len(self._ends)),
                                    dtype=float)
        self.session = SumoSession(self.scenario, self.config.sumo)
        links = [self.scenario.network.edges[e] for e in self.scenario.observed_links]
        self._flow_scale = np.array([e.lanes * FLOW_SCALE_PER_LANE for e in links], dtype=float)
        self._speed_scale = np.array([e.speed for e in links], dtype=float)
        self._interval = 0
        self._demand: DemandRealisation | None = None
        self._arrivals = np.zeros(self.scenario.timing.intervals)
        self._ttt_per_interval = np.zeros(self.scenario.timing.intervals)
        self._finished = np.zeros(len(self._ends), dtype=np.int64)
        self._in_system = np.zeros(len(self._ends), dtype=np.int64)
        self._ratios: list[dict[str, list[float]]] = []
        self.episode_seed: int | None = None

    # -- gymnasium API ---------------------------------------------------------------------------

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode. Its seed is ``seed`` if given, else drawn from ``self.np_random``.

        The episode seed fixes both the demand draw and SUMO's ``--seed``. Options:
        ``{"demand": "mean"}`` runs the deterministic mean demand instead;
        ``{"counts": array}`` runs exactly these vehicles per OD and interval.
        """
        super().reset(seed=seed)
        self.episode_seed = int(seed) if seed is not None else int(
            self.np_random.integers(0, 2**31 - 1))
        options = options or {}
        if "counts" in options:
            self._demand = self._given_counts(options["counts"])
        else:
            mean = options.get("demand") == "mean"
            self._demand = realise_demand(self.scenario, self.config.beta,
                                          None if mean else self.episode_seed)
        self.session.start(self.episode_seed, self._incidents)
        self._interval = 0
        self._arrivals = np.zeros(self.scenario.timing.intervals)
        self._ttt_per_interval = np.zeros(self.scenario.timing.intervals)
        self._finished[:] = 0
        self._in_system[:] = 0
        self._ratios = []
        info = self._info()
        info["demand_rates"] = self._demand.rates.copy()
        info["demand_counts"] = self._demand.counts.copy()
        return self._observation(initial=True), info

    def step(self, action):
        if self._demand is None or not self.session.is_running:
            raise RuntimeError("call reset() before step()")
        timing = self.scenario.timing
        if self._interval >= timing.intervals:
            raise RuntimeError("episode is over: call reset()")
        try:
            controlled = self.action_map.to_ratios(action)
        except ValueError as exc:
            raise ValueError(f"invalid action: {exc}") from None
        k = self._interval
        ratios = self._insert_interval(k, controlled)
        ledger = self.session.ledger
        arrived_before, ttt_before = ledger.arrived, ledger.ttt
        last = k == timing.intervals - 1
        self.session.advance((k + 1) * timing.interval)
        self._record_interval_end(k)
        observation = self._observation()
        if last:
            self._run_clearance()
        self._arrivals[k] = ledger.arrived - arrived_before
        self._ttt_per_interval[k] = ledger.ttt - ttt_before
        reward = self._reward(k)
        self._ratios.append(ratios)
        self._interval += 1
        info = self._info()
        info["applied_ratios"] = ratios
        info["detector_flows"] = self._detector_flows  # veh/h per observed link, interval k
        info["interval_demand"] = {od.id: int(self._demand.counts[i, k])
                                   for i, od in enumerate(self.scenario.ods)}
        if last:
            info.update(self._final_info())
            self.session.close()
        return observation, reward, last, False, info

    def close(self) -> None:
        self.session.close()

    def reward_definition(self) -> dict[str, Any]:
        """What this env's reward is: ``{"reward", "baseline" (Fbar per interval end, veh),
        "scale" (N, veh)}`` (training checks that every worker has the run's)."""
        return {"reward": self.config.reward, "baseline": self._baseline.tolist(),
                "scale": self.reward_scale}

    # -- helpers ---------------------------------------------------------------------------------

    def _given_counts(self, counts: np.ndarray) -> DemandRealisation:
        counts = np.asarray(counts)
        shape = (len(self.scenario.ods), self.scenario.timing.intervals)
        if counts.shape != shape or np.any(counts < 0) or np.any(counts != np.round(counts)):
            raise ValueError(f"counts must be non-negative integers of shape {shape}")
        counts = counts.astype(np.int64)
        return DemandRealisation(seed=None, counts=counts,
                                 rates=counts * 3600.0 / self.scenario.timing.interval)

    def _insert_interval(self, k: int, controlled: list[np.ndarray]) -> dict[str, list[float]]:
        """Insert every OD's vehicles departing in interval k (controlled ODs: the action's
        ratios, the others their baseline of k, :meth:`SumoSession.insert_interval`); return the
        ratios applied."""
        assert self._demand is not None
        by_od = dict(zip((od.id for od in self.action_map.ods), controlled, strict=True))
        ratios = [by_od.get(od.id, np.asarray(od.baseline_at(k), dtype=float))
                  for od in self.scenario.ods]
        return self.session.insert_interval(k, self._demand.counts[:, k], ratios)

    def _observation(self, initial: bool = False) -> np.ndarray:
        t = self._interval / self.scenario.timing.intervals
        if initial:
            flows = np.zeros(len(self._flow_scale))
            speeds = np.ones(len(self._speed_scale))
        else:
            flow, speed = self.session.detector_readings()
            self._detector_flows = flow.copy()
            flows, speeds = flow / self._flow_scale, speed / self._speed_scale
            t = (self._interval + 1) / self.scenario.timing.intervals
        obs = np.concatenate(([t], flows, speeds))
        return np.clip(obs, 0.0, OBSERVATION_HIGH).astype(np.float32)

    def _record_interval_end(self, end: int) -> None:
        """Vehicles finished and in the system (backlog included) at interval end ``end``."""
        now = self.session.now
        self._finished[end] = self.session.ledger.arrived
        self._in_system[end] = self.session.ledger.in_system(now)

    def _run_clearance(self) -> None:
        """Simulate the clearance interval by interval until the network is empty or the
        cut-off; the ends after an early finish keep F = vehicles, nobody in the system."""
        ledger = self.session.ledger
        for end in range(self.scenario.timing.intervals, len(self._ends)):
            if ledger.arrived == ledger.scheduled:  # every departure lies before the horizon
                self._finished[end] = ledger.scheduled
                self._in_system[end] = 0
                continue
            self.session.advance(int(self._ends[end]), stop_when_done=True)
            self._record_interval_end(end)

    def _reward(self, k: int) -> float:
        timing = self.scenario.timing
        if self.config.reward == "neg-ttt":
            return float(-self._ttt_per_interval[k] / (self.reward_scale * timing.interval))
        if k < timing.intervals - 1:  # the clearance's ends are not known yet
            return float((self._finished[k] - self._baseline[k]) / self.reward_scale)
        return float(step_rewards(self._finished, self._baseline, self.reward_scale,
                                  timing.intervals)[-1])

    def _info(self) -> dict[str, Any]:
        ledger = self.session.ledger
        now = self.session.now
        return {
            "episode_seed": self.episode_seed,
            "interval": self._interval,
            "time": now,
            "ttt": ledger.ttt,
            "arrived": ledger.arrived,
            "departed": ledger.departed,
            "pending": ledger.pending(now),
            "teleports": ledger.teleports,
        }

    def _final_info(self) -> dict[str, Any]:
        assert self._demand is not None
        ledger = self.session.ledger
        now = self.session.now
        return {
            "vehicles": ledger.scheduled,
            "pending_at_end": ledger.pending(now),
            "in_system_at_end": ledger.in_system(now),
            "end_time": now,
            "cutoff_reached": ledger.in_system(now) > 0,
            "arrivals_per_interval": self._arrivals.copy(),
            "finished_per_interval_end": self._finished.copy(),
            "in_system_per_interval_end": self._in_system.copy(),
            "ttt_per_interval": self._ttt_per_interval.copy(),
            "demand_counts": self._demand.counts.copy(),
            "ratios_per_interval": list(self._ratios),
        }
