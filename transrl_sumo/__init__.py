"""transrl_sumo: real-time system-optimal routing under uncertainty, SUMO as the true system.

Importing the package registers the gymnasium ids ``transrl_sumo/TwoRoute-v0``,
``transrl_sumo/Corridor-v0`` and ``transrl_sumo/Routing-v0`` (pass ``scenario=``); SUMO itself
is imported only when a simulation starts.
"""

from transrl_sumo.sumo.registration import register_envs

__version__ = "0.1.0"

register_envs()
