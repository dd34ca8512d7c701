"""n-step soft targets (rl/nstep.py) against hand-computed values on a buffer filled by hand.

The buffer (one worker, observation = the slot number) holds two episodes:

    slot     0  1  2 | 3   4   5   6
    reward   1  2  3 | 10  20  30  40
    done     -  -  T | -   -   -   -      (episode B still running: slot 6 is the newest)
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from transrl_sumo.rl.nstep import SoftNStepReplayBuffer, intermediate_soft_values

REWARDS = [1.0, 2.0, 3.0, 10.0, 20.0, 30.0, 40.0]
DONES = [False, False, True, False, False, False, False]


def _buffer(n_steps: int, gamma: float, size: int = 10) -> SoftNStepReplayBuffer:
    buffer = SoftNStepReplayBuffer(size, gym.spaces.Box(-100, 100, (1,), np.float32),
                                   gym.spaces.Box(0, 1, (1,), np.float32), device="cpu",
                                   n_envs=1, n_steps=n_steps, gamma=gamma)
    for slot, (reward, done) in enumerate(zip(REWARDS, DONES, strict=True)):
        buffer.add(np.array([[slot]], np.float32), np.array([[100 + slot]], np.float32),
                   np.array([[0.5]], np.float32), np.array([reward]), np.array([done]),
                   [{}])
    return buffer


def _sample(buffer: SoftNStepReplayBuffer, slots: list[int]):
    return buffer._get_samples(np.array(slots))


@pytest.mark.parametrize("gamma", [1.0, 0.5])
def test_three_step_targets_by_hand(gamma: float) -> None:
    g = gamma
    samples = _sample(_buffer(3, g), [0, 1, 2, 3, 5, 6])
    # slot 0: the whole of episode A (ends inside the window: no bootstrap)
    # slot 1, 2: up to A's end; slot 3: three steps of B, bootstrap from s' of slot 5;
    # slot 5: the window stops at the newest transition (slot 6) and bootstraps from there
    expected_returns = [1 + g * 2 + g**2 * 3, 2 + g * 3, 3.0, 10 + g * 20 + g**2 * 30,
                        30 + g * 40, 40.0]
    np.testing.assert_allclose(samples.rewards[:, 0], expected_returns, rtol=1e-6)
    np.testing.assert_array_equal(samples.dones[:, 0], [1, 1, 1, 0, 0, 0])
    np.testing.assert_allclose(samples.discounts[:, 0], [g**3, g**2, g, g**3, g**2, g],
                               rtol=1e-6)
    # s' is the next observation of the window's last slot
    np.testing.assert_array_equal(samples.next_observations[:, 0], [102, 102, 102, 105, 106,
                                                                    106])
    # intermediate states s_t+1, s_t+2 and their weights gamma^k (0 outside the window)
    np.testing.assert_array_equal(samples.intermediate_observations[:4, :, 0],
                                  [[1, 2], [2, 3], [3, 4], [4, 5]])
    np.testing.assert_allclose(samples.intermediate_discounts,
                               [[g, g**2], [g, 0], [0, 0], [g, g**2], [g, 0], [0, 0]],
                               rtol=1e-6)


@pytest.mark.parametrize("gamma", [1.0, 0.9])
def test_monte_carlo_window_is_the_rest_of_the_episode(gamma: float) -> None:
    """n_steps = 12 (two-route's episode length) >= any episode here: Monte-Carlo returns."""
    g = gamma
    samples = _sample(_buffer(12, g, size=20), [0, 3, 4])
    np.testing.assert_allclose(samples.rewards[:, 0],
                               [1 + g * 2 + g**2 * 3,
                                10 + g * 20 + g**2 * 30 + g**3 * 40,
                                20 + g * 30 + g**2 * 40], rtol=1e-6)
    np.testing.assert_array_equal(samples.dones[:, 0], [1, 0, 0])  # B: bootstrap at newest
    np.testing.assert_allclose(samples.discounts[:, 0], [g**3, g**4, g**3], rtol=1e-6)
    assert samples.intermediate_discounts.shape == (3, 11)
    np.testing.assert_allclose(samples.intermediate_discounts[0, :3], [g, g**2, 0])


def test_one_step_is_sb3s_replay_sample() -> None:
    samples = _sample(_buffer(1, 0.99), [0, 2, 4])
    np.testing.assert_array_equal(samples.rewards[:, 0], [1, 3, 20])
    np.testing.assert_array_equal(samples.dones[:, 0], [0, 1, 0])
    np.testing.assert_allclose(samples.discounts[:, 0], 0.99)
    assert samples.intermediate_discounts.shape == (3, 0)


def test_window_does_not_run_past_the_newest_slot_into_old_data() -> None:
    """A full circular buffer: slot 0 was overwritten last, slot 1 holds the oldest data."""
    buffer = _buffer(3, 1.0, size=7)  # slots 0..6 filled, pos wraps to 0
    buffer.add(np.array([[7]], np.float32), np.array([[107]], np.float32),
               np.array([[0.5]], np.float32), np.array([50.0]), np.array([False]), [{}])
    samples = _sample(buffer, [6, 0])
    # slot 6 (reward 40) then slot 0 (the newest: reward 50); slot 1 is older data
    np.testing.assert_allclose(samples.rewards[:, 0], [90, 50])
    np.testing.assert_array_equal(samples.next_observations[:, 0], [107, 107])
    assert not buffer.timeouts.any()  # the temporary truncation mark is undone


class _FixedActor:
    """log pi(a|s) = s (the observation), whatever the action: a hand-checkable soft term."""

    def action_log_prob(self, obs: th.Tensor) -> tuple[th.Tensor, th.Tensor]:
        return th.zeros_like(obs), obs.sum(dim=1)


class _HalfTeacher:
    def log_prob_squashed(self, obs: th.Tensor, actions: th.Tensor) -> th.Tensor:
        return th.full((obs.shape[0],), 0.5)


def test_intermediate_soft_terms_by_hand() -> None:
    """sum_{0<k<m} gamma^k (log pi_TC - log pi)(s_t+k): slot 0 with gamma 0.5 has the
    intermediate states 1 and 2: 0.5 (0.5 - 1) + 0.25 (0.5 - 2) = -0.625; slot 1 only state 2:
    0.5 (0.5 - 2) = -0.75; slot 2 none; slot 3 states 4, 5: 0.5 (-3.5) + 0.25 (-4.5)."""
    samples = _sample(_buffer(3, 0.5), [0, 1, 2, 3])
    soft = intermediate_soft_values(_FixedActor(), _HalfTeacher(), samples)
    np.testing.assert_allclose(soft[:, 0], [-0.625, -0.75, 0.0, -1.75 - 1.125], rtol=1e-6)
