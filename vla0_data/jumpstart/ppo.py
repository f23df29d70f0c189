"""PPO (Stable-Baselines3) with sparse teacher guidance and the directional regulariser.

Three extensions of SB3's PPO, each small:

- ``GuidedRolloutBuffer`` stores, beside every transition, the teacher's per-step target and a
  mask that is on inside a teacher window; minibatches carry both.
- ``TeacherCallback`` asks the teacher during rollouts, within the schedule's budget: at the end
  of a step it may open a window of ``window`` steps for an environment that has none, so the
  observation the teacher sees is the one the next actions are taken from.
- ``GuidedPPO.train`` is PPO's clipped update with ``coef * directional_loss`` added; the
  coefficient is the schedule's, zero once guidance is off.
"""

from __future__ import annotations

import time
from typing import Any, NamedTuple

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback

from vla0_data.jumpstart.guidance import GuidanceSchedule, TeacherAdapter, discretize
from vla0_data.jumpstart.loss import directional_loss


class GuidedSamples(NamedTuple):
    observations: torch.Tensor
    actions: torch.Tensor
    old_values: torch.Tensor
    old_log_prob: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor
    teacher_target: torch.Tensor
    teacher_mask: torch.Tensor


class GuidedRolloutBuffer(RolloutBuffer):
    def reset(self) -> None:
        super().reset()
        dim = int(np.prod(self.action_space.shape))
        self.teacher_target = np.zeros((self.buffer_size, self.n_envs, dim), dtype=np.float32)
        self.teacher_mask = np.zeros((self.buffer_size, self.n_envs), dtype=np.float32)

    def get(self, batch_size: int | None = None):
        if not self.generator_ready:
            self._flat_target = self.swap_and_flatten(self.teacher_target)
            self._flat_mask = self.swap_and_flatten(self.teacher_mask).reshape(-1)
        yield from super().get(batch_size)

    def _get_samples(self, batch_inds: np.ndarray, env: Any = None) -> GuidedSamples:
        base = super()._get_samples(batch_inds, env)
        return GuidedSamples(
            *base, self.to_torch(self._flat_target[batch_inds]), self.to_torch(self._flat_mask[batch_inds])
        )


class TeacherCallback(BaseCallback):
    """Queries the teacher within the schedule's budget and writes targets into the buffer."""

    def __init__(self, adapter: TeacherAdapter, schedule: GuidanceSchedule, image: bool = False) -> None:
        super().__init__()
        self.adapter = adapter
        self.schedule = schedule
        self.image = image
        self.total_queries = 0
        self.total_steps = 0
        self.failures: dict[str, int] = {}  # teacher answers skipped, by cause
        self.teacher_seconds = 0.0  # wall-clock spent rendering for and asking the teacher
        self.episode_returns: list[float] = []
        self.successes: list[tuple[int, bool]] = []  # (timesteps at episode end, success)

    def _on_rollout_start(self) -> None:
        buf = self.model.rollout_buffer
        self.window_left = np.zeros(self.training_env.num_envs, dtype=int)
        self.pending: dict[int, np.ndarray] = {}
        self.queries = 0
        self.budget = self.schedule.budget(buf.buffer_size * buf.n_envs)
        self.rollout_returns: list[float] = []
        self._current = np.zeros(self.training_env.num_envs)
        self._maybe_query(0)

    def _maybe_query(self, pos: int) -> None:
        """Open windows starting at buffer position ``pos`` for environments without one."""
        buf = self.model.rollout_buffer
        if pos >= buf.buffer_size:
            return
        ask = []
        for i in range(self.training_env.num_envs):
            if self.window_left[i] > 0 or self.queries + len(ask) >= self.budget:
                continue
            ask.append(i)
        if ask:
            t0 = time.perf_counter()
            obs = [
                o | {"env": i}
                for i, o in zip(
                    ask,
                    self.training_env.env_method("teacher_observation", self.image, indices=ask),
                    strict=True,
                )
            ]
            deltas = self._ask(obs)
            self.teacher_seconds += time.perf_counter() - t0
            self.queries += len(ask)
            for i, delta in zip(ask, deltas, strict=True):
                if delta is None:  # counted; this query opens no window
                    continue
                steps = discretize(delta, self.schedule.config.window)
                self.pending[i] = steps
                self.window_left[i] = len(steps)
        for i, steps in list(self.pending.items()):
            k = len(steps) - self.window_left[i]
            buf.teacher_target[pos, i] = steps[k]
            buf.teacher_mask[pos, i] = 1.0
            self.window_left[i] -= 1
            if self.window_left[i] == 0:
                del self.pending[i]

    def _ask(self, observations: list[dict[str, Any]]) -> list[np.ndarray | None]:
        """The teacher's deltas (one batched call where it can), None for an answer that raised
        or was NaN/inf: counted by cause, and costing that query, never the run."""
        teacher = self.adapter.teacher
        batch = getattr(teacher, "batch", None)
        chunks: list[Any] = []
        if batch is not None:  # one model call for every environment asking now
            try:
                chunks = list(batch(observations))
            except Exception as e:  # the whole call failed: every query in it
                chunks = [e] * len(observations)
        else:
            for obs in observations:
                try:
                    chunks.append(teacher(obs))
                except Exception as e:
                    chunks.append(e)
        out: list[np.ndarray | None] = []
        for obs, chunk in zip(observations, chunks, strict=True):
            cause = f"raised {type(chunk).__name__}" if isinstance(chunk, Exception) else ""
            if not cause:
                try:
                    delta = self.adapter.delta_of(chunk, np.asarray(obs["joints"]))
                except Exception as e:
                    cause = f"raised {type(e).__name__}"
                else:
                    if np.isfinite(delta).all():
                        out.append(delta)
                        continue
                    cause = "not finite"
            self.failures[cause] = self.failures.get(cause, 0) + 1
            out.append(None)
        return out

    def _on_step(self) -> bool:
        dones = self.locals["dones"]
        rewards = self.locals["rewards"]
        self._current += rewards
        for i, done in enumerate(dones):
            if done:
                info = self.locals["infos"][i]
                self.rollout_returns.append(float(self._current[i]))
                self.episode_returns.append(float(self._current[i]))
                self.successes.append((self.num_timesteps, bool(info.get("is_success", False))))
                self._current[i] = 0.0
                self.pending.pop(i, None)  # a window never crosses an episode's end
                self.window_left[i] = 0
        self._maybe_query(self.locals["n_steps"] + 1)
        return True

    def _on_rollout_end(self) -> None:
        buf = self.model.rollout_buffer
        steps = buf.buffer_size * buf.n_envs
        self.total_queries += self.queries
        self.total_steps += steps
        mean = float(np.mean(self.rollout_returns)) if self.rollout_returns else 0.0
        self.schedule.update(mean, len(self.schedule.log), self.num_timesteps, self.queries, steps)


class GuidedPPO(PPO):
    """PPO whose update adds ``schedule.coef * directional_loss`` on teacher-masked steps."""

    def __init__(
        self,
        *args: Any,
        schedule: GuidanceSchedule | None = None,
        gripper_dim: int | None = -1,
        **kwargs: Any,
    ) -> None:
        kwargs.setdefault("rollout_buffer_class", GuidedRolloutBuffer)
        self.schedule = schedule or GuidanceSchedule()
        self.gripper_dim = gripper_dim
        self.aux_history: list[tuple[int, float, float]] = []  # (update, coef, mean directional loss)
        super().__init__(*args, **kwargs)

    def train(self) -> None:
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)
        clip = self.clip_range(self._current_progress_remaining)
        clip_vf = (
            self.clip_range_vf(self._current_progress_remaining) if self.clip_range_vf is not None else None
        )
        coef = self.schedule.coef
        aux_seen: list[float] = []
        stop = False
        for _ in range(self.n_epochs):
            for batch in self.rollout_buffer.get(self.batch_size):
                values, log_prob, entropy = self.policy.evaluate_actions(batch.observations, batch.actions)
                values = values.flatten()
                adv = batch.advantages
                if self.normalize_advantage and len(adv) > 1:
                    adv = (adv - adv.mean()) / (adv.std() + 1e-8)
                ratio = torch.exp(log_prob - batch.old_log_prob)
                policy_loss = -torch.min(adv * ratio, adv * torch.clamp(ratio, 1 - clip, 1 + clip)).mean()
                if clip_vf is not None:
                    values = batch.old_values + torch.clamp(values - batch.old_values, -clip_vf, clip_vf)
                value_loss = torch.nn.functional.mse_loss(batch.returns, values)
                entropy_loss = -torch.mean(-log_prob) if entropy is None else -torch.mean(entropy)
                loss = policy_loss + self.ent_coef * entropy_loss + self.vf_coef * value_loss
                if coef > 0 and bool(batch.teacher_mask.any()):
                    mean = self.policy.get_distribution(batch.observations).distribution.mean
                    aux = directional_loss(mean, batch.teacher_target, batch.teacher_mask, self.gripper_dim)
                    loss = loss + coef * aux
                    aux_seen.append(float(aux.detach()))
                with torch.no_grad():
                    log_ratio = log_prob - batch.old_log_prob
                    approx_kl = float(torch.mean((torch.exp(log_ratio) - 1) - log_ratio))
                if self.target_kl is not None and approx_kl > 1.5 * self.target_kl:
                    stop = True
                    break
                self.policy.optimizer.zero_grad()
                loss.backward()
                torch.nn.utils.clip_grad_norm_(self.policy.parameters(), self.max_grad_norm)
                self.policy.optimizer.step()
            if stop:
                break
        self._n_updates += self.n_epochs
        self.aux_history.append((self._n_updates, coef, float(np.mean(aux_seen)) if aux_seen else 0.0))
        self.logger.record("train/directional_coef", coef)
        self.logger.record("train/directional_loss", self.aux_history[-1][2])
