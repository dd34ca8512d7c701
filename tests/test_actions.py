"""The stick-breaking action map, largest-remainder rounding and interleaving."""

from __future__ import annotations

import numpy as np
import pytest

from transrl_sumo.actions import (
    DEGENERATE_STICK,
    ActionMap,
    interleave,
    largest_remainder,
    ratios_to_sticks,
    sticks_to_ratios,
)
from transrl_sumo.scenario.model import ODPair


def _od(name: str, k: int) -> ODPair:
    paths = tuple(tuple(f"e{j}") for j in range(k))
    return ODPair(id=name, origin="o", destination="d", demand=(1.0,), paths=paths,
                  controlled=True, baseline=(1.0,) + (0.0,) * (k - 1))


def test_sticks_to_ratios_by_hand() -> None:
    # a = (0.5, 0.5): r1 = 0.5, r2 = 0.5 * 0.5 = 0.25, r3 = 0.25
    np.testing.assert_allclose(sticks_to_ratios(np.array([0.5, 0.5])), [0.5, 0.25, 0.25])
    np.testing.assert_allclose(sticks_to_ratios(np.array([0.2])), [0.2, 0.8])
    np.testing.assert_allclose(sticks_to_ratios(np.array([1.0, 0.3])), [1.0, 0.0, 0.0])


@pytest.mark.parametrize("k", [2, 3, 5])
def test_round_trip_random_ratios(k: int) -> None:
    rng = np.random.default_rng(k)
    for _ in range(200):
        ratios = rng.dirichlet(np.ones(k))
        sticks = ratios_to_sticks(ratios)
        assert sticks.shape == (k - 1,) and np.all((0 <= sticks) & (sticks <= 1))
        np.testing.assert_allclose(sticks_to_ratios(sticks), ratios, atol=1e-12)
        # and the other direction: any interior action has exactly this preimage
        action = rng.uniform(0, 1, k - 1)
        np.testing.assert_allclose(ratios_to_sticks(sticks_to_ratios(action)), action, atol=1e-9)


def test_degenerate_corner_uses_convention() -> None:
    sticks = ratios_to_sticks(np.array([1.0, 0.0, 0.0]))
    np.testing.assert_allclose(sticks, [1.0, DEGENERATE_STICK])
    np.testing.assert_allclose(sticks_to_ratios(sticks), [1.0, 0.0, 0.0])
    np.testing.assert_allclose(ratios_to_sticks(np.array([0.0, 0.0, 1.0])), [0.0, 0.0])


def test_action_map_concatenates_controlled_ods() -> None:
    amap = ActionMap((_od("a", 2), _od("b", 1), _od("c", 3)))
    assert amap.size == 1 + 0 + 2
    ratios = amap.to_ratios(np.array([0.25, 0.5, 0.5]))
    np.testing.assert_allclose(ratios[0], [0.25, 0.75])
    np.testing.assert_allclose(ratios[1], [1.0])
    np.testing.assert_allclose(ratios[2], [0.5, 0.25, 0.25])
    back = amap.to_action(ratios)
    assert back.dtype == np.float32
    np.testing.assert_allclose(back, [0.25, 0.5, 0.5], atol=1e-7)


def test_action_map_clips_and_rejects_nan() -> None:
    amap = ActionMap((_od("a", 2),))
    np.testing.assert_allclose(amap.to_ratios(np.array([1.7]))[0], [1.0, 0.0])
    np.testing.assert_allclose(amap.to_ratios(np.array([-3.0]))[0], [0.0, 1.0])
    with pytest.raises(ValueError, match="NaN or inf"):
        amap.to_ratios(np.array([np.nan]))
    with pytest.raises(ValueError, match="NaN or inf"):
        amap.to_ratios(np.array([np.inf]))
    with pytest.raises(ValueError, match="1 entries"):
        amap.to_ratios(np.array([0.1, 0.2]))


def test_largest_remainder_by_hand() -> None:
    # 10 * (0.34, 0.33, 0.33) = 3.4, 3.3, 3.3 -> floors 3,3,3, one extra to the largest (first)
    np.testing.assert_array_equal(largest_remainder(10, np.array([0.34, 0.33, 0.33])), [4, 3, 3])
    # 7 * (0.5, 0.5) = 3.5, 3.5: tie -> lower index
    np.testing.assert_array_equal(largest_remainder(7, np.array([0.5, 0.5])), [4, 3])
    np.testing.assert_array_equal(largest_remainder(0, np.array([0.2, 0.8])), [0, 0])
    rng = np.random.default_rng(0)
    for _ in range(100):
        n, r = int(rng.integers(0, 500)), rng.dirichlet(np.ones(4))
        counts = largest_remainder(n, r)
        assert counts.sum() == n and np.all(np.abs(counts - n * r) < 1)


def test_interleave_spreads_paths_evenly() -> None:
    order = interleave(np.array([2, 4]))
    np.testing.assert_array_equal(order, [1, 0, 1, 1, 0, 1])
    order = interleave(np.array([5, 5]))
    np.testing.assert_array_equal(order, [0, 1, 0, 1, 0, 1, 0, 1, 0, 1])
    counts = np.array([7, 0, 13])
    order = interleave(counts)
    np.testing.assert_array_equal(np.bincount(order, minlength=3), counts)
    assert len(interleave(np.array([0, 0]))) == 0
