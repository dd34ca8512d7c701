"""TransRL (sb3-contrib layout: algorithm and policies)."""

from transrl_sumo.rl.transrl.policies import GaussianTeacher, MlpPolicy, TransRLPolicy
from transrl_sumo.rl.transrl.transrl import DEFAULT_ALPHA, TransRL

__all__ = ["DEFAULT_ALPHA", "GaussianTeacher", "MlpPolicy", "TransRL", "TransRLPolicy"]
