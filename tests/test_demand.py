"""Demand draws, seeding, cumulative rounding and the departure rule."""

from __future__ import annotations

import numpy as np
import pytest

from transrl_sumo.demand import departure_times, realise_demand, sample_rates, vehicle_counts
from transrl_sumo.scenario import load_scenario


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    from tests.conftest import TINY

    return load_scenario(TINY)


def test_mean_and_sd_follow_beta(tiny) -> None:
    mu = np.array(tiny.ods[0].demand)
    draws = np.stack([sample_rates(tiny, 0.2, seed)[0] for seed in range(4000)])
    np.testing.assert_allclose(draws.mean(axis=0), mu, rtol=0.02)
    np.testing.assert_allclose(draws.std(axis=0), 0.2 * mu, rtol=0.05)
    assert draws.min() >= 0


def test_same_seed_same_demand_and_different_seed_differs(tiny) -> None:
    a, b = sample_rates(tiny, 0.1, 7), sample_rates(tiny, 0.1, 7)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, sample_rates(tiny, 0.1, 8))


def test_beta_zero_and_mean_demand_are_deterministic(tiny) -> None:
    np.testing.assert_array_equal(sample_rates(tiny, 0.0, 3), [tiny.ods[0].demand])
    mean = realise_demand(tiny, 0.3, None)
    # 600, 1800, 1800, 300 veh/h over 60 s -> 10, 30, 30, 5 vehicles
    np.testing.assert_array_equal(mean.counts, [[10, 30, 30, 5]])


def test_negative_draws_are_clipped(tiny) -> None:
    rates = np.stack([sample_rates(tiny, 5.0, s) for s in range(20)])  # huge beta
    assert (rates == 0).mean() > 0.3 and rates.min() == 0


def test_cumulative_rounding_by_hand() -> None:
    # 90 veh/h for 60 s = 1.5 veh per interval: cumulative 1.5, 3, 4.5, 6 -> 2, 3, 5, 6
    np.testing.assert_array_equal(vehicle_counts(np.array([90.0] * 4), 60), [2, 1, 2, 1])
    counts = vehicle_counts(np.array([[123.4, 567.8, 0.0, 999.9]]), 300)
    expected_total = (123.4 + 567.8 + 999.9) * 300 / 3600
    assert abs(counts.sum() - expected_total) <= 0.5


def test_departure_times_uniform_integer_seconds() -> None:
    np.testing.assert_array_equal(departure_times(4, 600, 300), [600, 675, 750, 825])
    np.testing.assert_array_equal(departure_times(3, 0, 10), [0, 3, 6])
    assert len(departure_times(0, 0, 10)) == 0
    times = departure_times(500, 0, 300)  # more vehicles than seconds: several per second
    assert times.min() == 0 and times.max() == 299 and np.all(np.diff(times) >= 0)
