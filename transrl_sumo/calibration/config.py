"""Settings of a calibration (``transrl-sumo calibrate``)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from transrl_sumo.settings import MAX_WORKERS, SEED_MAX, setting, validate

#: Most seeds of one calibration (each seed is one run per probe group).
MAX_SEEDS = 20


def seeds_problem(value: Any) -> str | None:
    """A ``check``: 1 to MAX_SEEDS distinct integer seeds in [0, SEED_MAX]."""
    if not isinstance(value, tuple) or not value or not all(
            isinstance(s, int) and not isinstance(s, bool) for s in value):
        return f"must be 1 to {MAX_SEEDS} integer seeds, got {value!r}"
    if len(value) > MAX_SEEDS:
        return f"must be at most {MAX_SEEDS} seeds, got {len(value)}"
    bad = [s for s in value if not 0 <= s <= SEED_MAX]
    if bad:
        return f"must be seeds in [0, {SEED_MAX}], got {bad[0]}"
    if len(set(value)) != len(value):
        return f"must be distinct seeds, got {list(value)}"
    return None


@dataclass(frozen=True)
class CalibrationConfig:
    """How the calibration measures.

    Attributes:
        seeds: SUMO seeds; every value is the mean over them.
        window: s of stop-line counting per movement probe (rounded up to whole signal
            cycles where a signal acts).
        light_flow: veh/h on each light-demand route (free-flow travel times).
        light_span: s over which the light-demand vehicles depart.
        workers: parallel worker processes (one SUMO each); 1 runs in this process.
    """

    seeds: tuple[int, ...] = setting((1, 2), help="SUMO seeds to average over",
                                     check=seeds_problem, metavar="N")
    window: float = setting(360.0, help="s of stop-line counting per movement probe "
                            "(rounded up to whole signal cycles)", low=60.0, high=7200.0)
    light_flow: float = setting(60.0, help="veh/h per light-demand route (free-flow speeds)",
                                low=1.0, high=600.0)
    light_span: float = setting(900.0, help="s over which light-demand vehicles depart",
                                low=60.0, high=7200.0)
    workers: int = setting(2, help="parallel worker processes (one SUMO each)", low=1,
                           high=MAX_WORKERS)

    def __post_init__(self) -> None:
        validate(self)
