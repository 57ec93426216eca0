"""Evaluation, as the paper measures it: deterministic episodes on a separate, unchanged env
(never through SnapshotReset), every ``eval_every`` steps and at step 0."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from snapshotrl.wrappers import JumpStart

from .checkpoint import save_atomic
from .envs import make_env, method_wrapper, teacher_steps


def evaluate(
    policy: Callable[[np.ndarray], np.ndarray],
    env: gym.Env,
    episodes: int,
    seed: int,
    rollin: tuple[Callable[[np.ndarray], np.ndarray], int] | None = None,
):
    """Returns and lengths of ``episodes`` deterministic episodes, reset with seeds seed, seed+1...

    ``rollin=(teacher, h)``: JSRL's combined policy, the teacher for the first ``h`` steps of
    each episode and ``policy`` after (its return is the whole episode's)."""
    returns, lengths = [], []
    teacher, h = rollin if rollin is not None else (policy, 0)
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        total, length, done = 0.0, 0, False
        while not done:
            actor = teacher if length < h else policy
            obs, reward, terminated, truncated, _ = env.step(actor(obs))
            total += float(reward)
            length += 1
            done = terminated or truncated
        returns.append(total)
        lengths.append(length)
    return np.array(returns), np.array(lengths)


class Evaluations:
    """Evaluation every ``eval_every`` steps on the unchanged env, each step at most once.

    With ``model`` (step -> the model file's contents), the model of the best evaluation so
    far is kept in ``best_model.pt``: off-policy learners on Hopper and Walker2d often score
    far lower at the end of a run than at their best, and a teacher is wanted at its best.
    With ``keep_models`` too, the model of every evaluation at a multiple of it is kept in
    ``models/`` (teachers of several levels from one run).
    """

    def __init__(
        self,
        files: Any,
        config: Any,
        policy: Callable[[np.ndarray], np.ndarray],
        train_env: gym.Env,
        progress: Any,
        model: Callable[[int], dict[str, Any]] | None = None,
    ) -> None:
        self.files, self.config, self.policy = files, config, policy
        self.env = make_env(config.env_id, config.env_kwargs)  # never through SnapshotReset
        self.train_env, self.progress, self.model = train_env, progress, model
        done = files.dir.evaluated_returns()  # after a resume: only those up to the checkpoint
        self.done = set(done)
        self.best = max(done.values(), default=-np.inf)
        if done:  # a resumed run shows its last evaluation from its first progress line on
            progress.last_eval = done[max(done)]

    def __call__(self, step: int, wall_time: float, final: bool = False) -> None:
        """Evaluate at multiples of ``eval_every``, and at the run's end (``final``) whatever
        its length, so that a run shorter than ``eval_every`` is still scored. A run extended
        later keeps that evaluation at its old end (off the grid, if the end was); the report
        compares runs on the steps they all share."""
        if (step % self.config.eval_every and not final) or step in self.done:
            return
        # The seeds depend on the step only, so a resumed run evaluates exactly as a whole one.
        returns, lengths = evaluate(
            self.policy, self.env, self.config.eval_episodes, seed=self.config.seed + 10_000 + step
        )
        in_phase = bool(getattr(self.train_env, "in_phase", False))
        self.files.log_evaluation(
            step, returns, lengths, wall_time, in_phase, teacher_steps(self.train_env)
        )
        self.done.add(step)
        self._curriculum(step)
        self.progress.last_eval = float(returns.mean())
        keep = getattr(self.config, "keep_models", 0)
        if self.model is not None and keep and step % keep == 0:
            path = self.files.dir.kept_model(step)
            path.parent.mkdir(exist_ok=True)
            selected = (
                f"the model at step {step} of the run, which scored {returns.mean():.1f} on its "
                f"{self.config.eval_episodes} evaluation episodes there"
            )
            save_atomic({**self.model(step), "selected": selected}, path)
        if self.model is not None and returns.mean() > self.best:
            self.best = float(returns.mean())
            selected = (
                f"the best of the run's evaluations ({self.config.eval_episodes} episodes every "
                f"{self.config.eval_every} steps): {self.best:.1f} at step {step} of the run"
            )
            save_atomic({**self.model(step), "selected": selected}, self.files.dir.best_model)

    def _curriculum(self, step: int) -> None:
        """JSRL's return curriculum: evaluate the combined policy (the teacher's roll-in at the
        current stage, then the student) on the same episodes, and let the wrapper decide
        whether to move on. Only once learning has started: before, the student does not
        change, and unchanged returns would pass stage after stage."""
        jump = method_wrapper(self.train_env)
        if not isinstance(jump, JumpStart) or jump.curriculum != "return":
            return
        h = jump.rollin_steps()
        if h == 0 or step < getattr(self.config, "learning_starts", 0):
            return
        returns, _ = evaluate(
            self.policy,
            self.env,
            self.config.eval_episodes,
            seed=self.config.seed + 10_000 + step,
            rollin=(jump.teacher, h),
        )
        jump.observe_return(float(returns.mean()))
        self.files.scalars(
            "jsrl",
            {"combined_return": returns.mean(), "rollin": h, "next_rollin": jump.rollin_steps()},
            step,
        )

    def close(self) -> None:
        self.env.close()
