"""Dynamic traffic assignment (MSA for DUE and SO) over a network-loader interface."""

from transrl_sumo.dta.ctm_loader import CTMLoader
from transrl_sumo.dta.loading import Loading, NetworkLoader
from transrl_sumo.dta.msa import Solution, SolverConfig, solve

__all__ = ["CTMLoader", "Loading", "NetworkLoader", "Solution", "SolverConfig", "solve"]
