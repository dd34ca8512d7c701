"""Path-based cell transmission model: the approximate physics model M~ (no SUMO, no RL)."""

from transrl_sumo.ctm.kernel import CTMArrays
from transrl_sumo.ctm.loading import CTMResult, load
from transrl_sumo.ctm.network import CTMConfig, CTMNetwork, build_ctm

__all__ = ["CTMArrays", "CTMConfig", "CTMNetwork", "CTMResult", "build_ctm", "load"]
