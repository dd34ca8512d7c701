"""Demand over the scenario's intervals: a time profile for a static matrix, resampling otherwise.

Static matrix (one number per OD: its trips, e.g. TNTP's peak-hour matrix in veh/h over one
hour): all ``trips * scale`` vehicles depart within the horizon H, at a rate following the
profile:

- ``peak``: rate(t) = m * (1 - 0.5 cos(2 pi t / H)), m = trips * scale * 3600 / H veh/h: half the
  mean rate at the start and end of the horizon, 1.5 times it at mid-horizon (peak : shoulder
  = 3 : 1). Each interval gets the exact average of rate(t) over it, so the intervals add up to
  exactly ``trips * scale`` vehicles.
- ``flat``: rate(t) = m.

Dynamic demand (rates per source interval of D s): the vehicles of each source interval are
moved into the scenario's intervals by time overlap (the source's rate is constant within its
interval), so totals are kept exactly; the profile does not apply.

Units: veh/h for rates, s for times, vehicles for totals.
"""

from __future__ import annotations

import math

from transrl_sumo.errors import UsageError

#: Amplitude of the ``peak`` profile (relative to the mean rate).
PEAK_AMPLITUDE = 0.5


def profile_weights(profile: str, intervals: int) -> tuple[float, ...]:
    """Mean rate of each interval relative to the mean over the horizon (they average to 1)."""
    if profile == "flat":
        return (1.0,) * intervals
    if profile != "peak":
        raise ValueError(f"unknown profile {profile!r}")  # ImportConfig checks the choice
    step = 2.0 * math.pi / intervals
    return tuple(1.0 - PEAK_AMPLITUDE * (math.sin(step * (i + 1)) - math.sin(step * i)) / step
                 for i in range(intervals))


def spread_static(trips: float, scale: float, profile: str, interval: int,
                  intervals: int) -> tuple[float, ...]:
    """Rates (veh/h per interval) under which ``trips * scale`` vehicles depart in the horizon."""
    mean_rate = trips * scale * 3600.0 / (interval * intervals)
    return tuple(mean_rate * w for w in profile_weights(profile, intervals))


def resample(rates: tuple[float, ...], source_interval: float, scale: float, interval: int,
             intervals: int) -> tuple[float, ...]:
    """Rates (veh/h) per scenario interval from rates per source interval, totals kept.

    Raises:
        UsageError: if the source has demand after the horizon (it would be lost).
    """
    horizon = interval * intervals
    vehicles = [0.0] * intervals
    for j, rate in enumerate(rates):
        start, end = j * source_interval, (j + 1) * source_interval
        if rate > 0 and end > horizon + 1e-9:
            raise UsageError(f"--horizon {horizon} s ends before the source's demand (which "
                             f"runs to {end:g} s): give a longer --horizon or none")
        for i in range(int(start // interval), min(intervals, math.ceil(end / interval))):
            overlap = min(end, (i + 1) * interval) - max(start, i * interval)
            if overlap > 0:
                vehicles[i] += rate * scale * overlap / 3600.0
    return tuple(v * 3600.0 / interval for v in vehicles)


def source_horizon(rates_length: int, source_interval: float, interval: int) -> int:
    """The source's demand period rounded up to whole scenario intervals, s."""
    return interval * max(1, math.ceil(rates_length * source_interval / interval - 1e-9))
