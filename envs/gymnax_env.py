"""A gymnax environment behind the `envs.base` contract, so the learners take it as it is.

`wrap(env)` gives an `Environment` whose observation is the gymnax one rescaled to [0, 1] by its
`observation_space(params)` bounds where they are finite (the networks' inputs live there,
SPEC 2.1), whose `step` never auto-resets (the learner owns the trial loop) and whose `info`
holds the contract's "steps" and "truncated". The action space must be discrete with at most 4
actions; network output code c selects action c % num_actions (`envs.base.action_decoding`).
Params are `GymnaxParams(inner=<the gymnax params>, max_steps=...)`; `max_steps` defaults to the
gymnax params' `max_steps_in_episode`, and a trial also ends there.

Only the gymnax API is used (`reset`, `step`, `num_actions`, `observation_space`,
`default_params`, `step_env`), so gymnax itself is needed only by the caller that made the env.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.base import Environment, check_param


@struct.dataclass
class GymnaxParams:
    """inner: the gymnax env's params; max_steps: the trial cap (moves), >= 1."""

    inner: object
    max_steps: int = struct.field(pytree_node=False, default=200)

    def validate(self) -> None:
        check_param("max_steps", self.max_steps, lambda v: v >= 1, "[1, inf)")


@struct.dataclass
class GymnaxState:
    inner: object
    steps: jax.Array


class GymnaxEnv(Environment[GymnaxState, GymnaxParams]):
    """See the module docstring. `name`: the gymnax env's `name` or class name."""

    def __init__(self, env, params=None):
        self.inner = env
        inner_params = env.default_params if params is None else params
        cap = int(getattr(inner_params, "max_steps_in_episode", 200))
        n = int(env.num_actions)
        if not 1 <= n <= 4:
            raise ValueError(
                f"gymnax env {type(env).__name__} has {n} actions; the learners take discrete "
                "action spaces of at most 4 actions (SPEC 2.6)"
            )
        space = env.observation_space(inner_params)
        shape = tuple(getattr(space, "shape", ()))
        if len(shape) != 1:
            raise ValueError(
                f"gymnax env {type(env).__name__} has observations of shape {shape}; the learners "
                "take flat vectors"
            )
        self._obs_size = int(shape[0])
        low = np.broadcast_to(np.asarray(space.low, np.float32), shape)
        high = np.broadcast_to(np.asarray(space.high, np.float32), shape)
        finite = np.isfinite(low) & np.isfinite(high) & (high > low)
        self._low = np.where(finite, low, 0.0).astype(np.float32)
        self._span = np.where(finite, high - low, 1.0).astype(np.float32)
        self.name = getattr(env, "name", type(env).__name__)
        super().__init__(GymnaxParams(inner=inner_params, max_steps=cap))

    @property
    def num_actions(self) -> int:
        return int(self.inner.num_actions)

    @property
    def obs_size(self) -> int:
        return self._obs_size

    def _scale(self, obs: jax.Array) -> jax.Array:
        return (jnp.asarray(obs, jnp.float32).reshape(-1) - self._low) / self._span

    def reset_env(self, key: jax.Array, params: GymnaxParams):
        obs, inner = self.inner.reset(key, params.inner)
        return self._scale(obs), GymnaxState(inner=inner, steps=jnp.zeros((), jnp.int32))

    def step_env(self, key: jax.Array, state: GymnaxState, action: jax.Array, params: GymnaxParams):
        # step_env, not step: gymnax's step auto-resets, and the learner owns the trial loop.
        # gymnax >= 1 returns the natural end ("terminated"); older versions fold the time
        # limit into it, which the cap (at the gymnax limit by default) takes back out.
        obs, inner, reward, terminated, _ = self.inner.step_env(
            key, state.inner, action, params.inner
        )
        steps = state.steps + 1
        capped = steps >= params.max_steps
        terminated = jnp.asarray(terminated, bool)
        if not hasattr(self.inner, "is_truncated"):
            terminated = terminated & ~capped
        done = terminated | capped
        truncated = capped & ~terminated
        info = {"steps": steps, "truncated": truncated}
        return self._scale(obs), GymnaxState(inner=inner, steps=steps), reward, done, info


_WRAPPED: dict = {}


def wrap(env) -> GymnaxEnv:
    """The `GymnaxEnv` of a gymnax env object, one per object (so runs on it share kernels)."""
    if id(env) not in _WRAPPED or _WRAPPED[id(env)][0] is not env:
        _WRAPPED[id(env)] = (env, GymnaxEnv(env))
    return _WRAPPED[id(env)][1]
