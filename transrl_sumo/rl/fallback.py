"""Safety fallback during training (an option beyond the paper): stay near the teacher.

With ``TrainConfig.fallback_distance = D`` (action units: the sticks of
:mod:`transrl_sumo.actions`, in [0, 1]), every action TransRL executes while training is
checked against the teacher's action ``mu(s)`` at the same observation: if the max-norm distance
``max_i |a_i - mu_i(s)|`` exceeds D, the teacher's action is executed instead, and it is the
executed action that the replay buffer stores (the critic learns what was done). This applies
to every training step, warm-up included. D = 0 executes the teacher always (any sampled action
differs from mu(s)); D = 1 never overrides (the box has width 1). Evaluation (``predict``) is
never overridden: the fallback protects the system *while* it learns.

Overrides are counted per worker and reported per training episode (``overridden_steps`` in
episodes.csv, :func:`take_episode_overrides`). Workers run in lockstep and every episode has
the same number of steps, so at every checkpoint (a round boundary) all counts are 0: the
counts need no checkpoint state of their own.

The teacher is read from the model by :func:`teacher_of`: ``model.policy.teacher`` (the
teacher inside the TransRL policy), else ``model.teacher``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch as th

#: Attributes set on the model (saved with it by SB3, so a resumed run keeps them).
DISTANCE = "fallback_distance"
COUNTS = "fallback_counts"


def teacher_of(model: Any) -> Any:
    """The model's teacher (``policy.teacher``, else ``teacher``) if it has a mean action.

    Raises:
        ValueError: for a model without a Gaussian teacher (SAC, PPO, a flat teacher).
    """
    for owner in (getattr(model, "policy", None), model):
        teacher = getattr(owner, "teacher", None)
        if teacher is not None and hasattr(teacher, "mean"):
            return teacher
    raise ValueError(f"the safety fallback needs a model with a teacher, got "
                     f"{type(model).__name__} without one")


def teacher_actions(model: Any, observations: np.ndarray) -> np.ndarray:
    """The teacher's deterministic actions at ``observations`` (n, obs_dim), action units:
    ``teacher.action`` where defined (the teacher policy's mode), else its mean mu(s)."""
    teacher = teacher_of(model)
    act = getattr(teacher, "action", None) or teacher.mean
    with th.no_grad():
        obs = th.as_tensor(np.asarray(observations, dtype=np.float32), device=model.device)
        return act(obs).cpu().numpy().astype(np.float32)


def enable(model: Any, distance: float | None) -> None:
    """Turn the fallback on (a distance) or off (None) for ``model``'s training.

    Raises:
        ValueError: for a distance on a model without a teacher.
    """
    setattr(model, DISTANCE, None if distance is None else float(distance))
    if distance is not None:
        teacher_of(model)
        setattr(model, COUNTS, np.zeros(model.n_envs, dtype=np.int64))


def override(model: Any, actions: np.ndarray,
             buffer_actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Executed and stored actions after the fallback (unchanged when it is off).

    Args:
        model: the off-policy model; its ``_last_obs`` are the observations acted on.
        actions: (n_envs, d) actions about to be executed, action units.
        buffer_actions: the same, as stored in the replay buffer (SB3's [-1, 1] scaling).
    """
    distance = getattr(model, DISTANCE, None)
    if distance is None:
        return actions, buffer_actions
    teacher = teacher_actions(model, model._last_obs)
    far = np.max(np.abs(actions - teacher), axis=1) > distance
    counts = getattr(model, COUNTS)
    counts += far
    if not far.any():
        return actions, buffer_actions
    executed = np.where(far[:, None], teacher, actions).astype(actions.dtype)
    stored = np.where(far[:, None], model.policy.scale_action(teacher),
                      buffer_actions).astype(buffer_actions.dtype)
    return executed, stored


def take_episode_overrides(model: Any, worker: int) -> int:
    """Overridden steps of ``worker``'s episode that just ended (0 without the fallback); the
    worker's count restarts at 0."""
    counts = getattr(model, COUNTS, None)
    if getattr(model, DISTANCE, None) is None or counts is None:
        return 0
    taken = int(counts[worker])
    counts[worker] = 0
    return taken
