"""``transrl-sumo calibrate``: the CTM's parameters measured in SUMO on the scenario itself.

Free-flow speeds per link (light demand) and discharge capacities per turning movement
(saturating probes at the stop line, signals as they run; no link capacities, see
:mod:`.estimate`), written as
``calibration.toml`` (:mod:`transrl_sumo.scenario.calibration_file`), which the scenario loader
merges under scenario.toml's explicit values. Modules: :mod:`.probes` (what to simulate),
:mod:`.simulate` (SUMO runs), :mod:`.estimate` (readings to parameters), :mod:`.write` (the
file), :mod:`.run` (the whole, in parallel).
"""

from transrl_sumo.calibration.config import CalibrationConfig
from transrl_sumo.calibration.run import (
    CalibrationPlan,
    CalibrationReport,
    plan_calibration,
    run_calibration,
)

__all__ = ["CalibrationConfig", "CalibrationPlan", "CalibrationReport", "plan_calibration",
           "run_calibration"]
