"""Options of ``transrl-sumo import`` shared by every source format (:class:`ImportConfig`).

Units: seconds (s) for times, veh/h for demand. Each field is a
:func:`~transrl_sumo.settings.setting` (default, help, bounds), so the command line builds its
options from it.
"""

from __future__ import annotations

from dataclasses import dataclass

from transrl_sumo.scenario.load import MAX_EPISODE_S, MAX_PATHS
from transrl_sumo.settings import SettingError, setting, validate

#: Time profiles that spread a static (one-period) OD matrix over the horizon (see :mod:`.profile`).
PROFILES = ("peak", "flat")
#: Horizon of a static OD matrix when ``--horizon`` is not given, s (one peak hour).
STATIC_HORIZON_S = 3600
#: Most controlled ODs and observed links one import may ask for.
MAX_SELECTED = 10_000


@dataclass(frozen=True)
class ImportConfig:
    """What the importer decides for every format (the format's own options are separate).

    Attributes:
        interval: control and demand interval of the scenario, s.
        horizon: demand period, s, a multiple of ``interval``; None: 3600 s for a static
            matrix, the source's own demand period (rounded up to whole intervals) otherwise.
        clearance: longest simulated time after the horizon, s.
        demand_scale: factor on every demand value of the source.
        profile: time profile of a static matrix (``peak`` or ``flat``, see :mod:`.profile`).
        k: paths per OD (loop-free, shortest by free-flow time, overlap-filtered).
        max_overlap: drop a candidate path sharing more than this share of its length with a
            path already chosen (0..1].
        controlled: the K ODs with most demand that have at least 2 paths are controlled.
        observe: the M most-used non-connector links on controlled paths are observed.
        name: scenario name; None: the source's name.
    """

    interval: int = setting(300, help="control and demand interval, s", low=1,
                            high=MAX_EPISODE_S)
    horizon: int | None = setting(None, help="demand period, s, a multiple of --interval "
                                  "(default: 3600 for a static matrix, else the source's)",
                                  low=1, high=MAX_EPISODE_S, integer=True)
    clearance: int = setting(3600, help="longest simulated time after the horizon, s", low=0,
                             high=MAX_EPISODE_S)
    demand_scale: float = setting(1.0, help="factor on every demand value of the source",
                                  low=0.0, high=100.0, low_open=True)
    profile: str = setting("peak", help="time profile spreading a static OD matrix over the "
                           "horizon", choices=PROFILES)
    k: int = setting(3, help="paths per OD (loop-free, shortest by free-flow time)", low=1,
                     high=MAX_PATHS)
    max_overlap: float = setting(0.9, help="drop a path sharing more than this share of its "
                                 "length with a chosen one", low=0.0, high=1.0, low_open=True)
    controlled: int = setting(14, help="control the K ODs with most demand that have >= 2 paths",
                              low=0, high=MAX_SELECTED)
    observe: int = setting(14, help="observe the M most-used links on controlled paths",
                           low=0, high=MAX_SELECTED)
    name: str | None = setting(None, help="scenario name (default: the source's)",
                               check=lambda v: None if isinstance(v, str) and v.strip()
                               else f"must be a non-empty name, got {v!r}")

    def __post_init__(self) -> None:
        validate(self)
        if self.horizon is not None and self.horizon % self.interval:
            raise SettingError(ImportConfig, "horizon",
                               f"must be a multiple of interval ({self.interval} s), got "
                               f"{self.horizon}")
