"""The true system: SUMO through libsumo, and the gymnasium routing environment."""

from transrl_sumo.sumo.env import EnvConfig, RoutingEnv
from transrl_sumo.sumo.options import SumoOptions
from transrl_sumo.sumo.session import SumoSession

__all__ = ["EnvConfig", "RoutingEnv", "SumoOptions", "SumoSession"]
