"""TransRL (sb3-contrib layout: algorithm and policies)."""

from transrl_sumo.rl.transrl.policies import GaussianTeacher, MlpPolicy
from transrl_sumo.rl.transrl.transrl import TransRL

__all__ = ["GaussianTeacher", "MlpPolicy", "TransRL"]
