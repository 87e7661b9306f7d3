"""The environment contract shared by every jaxlcs environment, after gymnax's `Environment`.

An environment object holds no mutable state: everything that changes lives in a `State` pytree
and every knob in a `Params` pytree (both `flax.struct.dataclass`), so `reset` and `step` are pure
functions that `jax.jit` (with the env as a closure or static argument) and `jax.vmap` (over keys,
states and params) handle directly. Unlike gymnax, `step` never auto-resets: the learner owns the
trial loop (SPEC 1) and decides what happens after `done`.

Device side: `reset`, `step` and everything they call. Host side: `validate_params`, `check_param`.

What a learner needs of an env is `reset`, `step`, `num_actions` (at most 4) and `obs_size`. The
paper's tasks add facts a learner uses where an env offers them, each an optional protocol that
the learner looks for by attribute, never by the env's name:

- `action_decoding`: a tuple of 4 action indices, one per network output code (H,H), (H,L),
  (L,H), (L,L) (SPEC 2.6); without it, code c means action `c % num_actions` (`action_decoding`
  below);
- `reset_probe(key, params) -> (obs, state)`: the start of a probe trial (SPEC 1.1); without it
  a run has no probes;
- `trial_optimum(state, params) -> int32 []`: the fewest moves to the goal from a trial's start
  state (the optimal-steps curves and the exact probe rule, SPEC 5.2);
- `probe_optimum(params) -> int` (host side): the fewest moves from the unjittered probe start
  (the default probe rule's bound, `jaxlcs.metrics`);
- `info["bump"]` (bool []): the step ended the action set in control (TCS, SPEC 5.5; Khepera's
  bumpers).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import Any, Generic, Protocol, TypeVar

import jax
import jax.numpy as jnp
import numpy as np


class EnvParams(Protocol):
    """What `Environment` needs of a params dataclass: a host-side range check."""

    def validate(self) -> None: ...


StateT = TypeVar("StateT")
ParamsT = TypeVar("ParamsT", bound=EnvParams)

Info = dict[str, jax.Array]


class Environment(ABC, Generic[StateT, ParamsT]):
    """Base class: public `reset`/`step` over the concrete env's `reset_env`/`step_env`.

    Shapes below are for one environment; `jax.vmap` adds a leading batch axis to every array.
    """

    def __init__(self, default_params: ParamsT) -> None:
        default_params.validate()
        self._default_params = default_params

    @property
    def default_params(self) -> ParamsT:
        """The params `reset`/`step` use when none are passed (the ones `envs.make` returned)."""
        return self._default_params

    def validate_params(self, params: ParamsT) -> None:
        """Host side: raise ValueError naming the field and its allowed range.

        Checks concrete values only (python/numpy numbers, or a batch of them before a vmap); traced
        values inside jit/vmap are skipped, so learners should call this once before tracing.
        """
        params.validate()

    def reset(self, key: jax.Array, params: ParamsT | None = None) -> tuple[jax.Array, StateT]:
        """Start a trial. Returns `(obs: float32 [obs_size], state)`."""
        params = self._default_params if params is None else params
        self.validate_params(params)
        return self.reset_env(key, params)

    def step(
        self,
        key: jax.Array,
        state: StateT,
        action: jax.Array | int,
        params: ParamsT | None = None,
    ) -> tuple[jax.Array, StateT, jax.Array, jax.Array, Info]:
        """Apply `action` (int in [0, num_actions)) once.

        Returns `(obs: float32 [obs_size], state, reward: float32 [], done: bool [], info)`, where
        `done` is True at the goal or at the trial cap, and `info` holds at least `"steps"`
        (int32 [], moves made this trial) and `"truncated"` (bool [], the cap ended the trial before
        the goal).
        """
        params = self._default_params if params is None else params
        obs, state, reward, done, info = self.step_env(
            key, state, jnp.asarray(action, jnp.int32), params
        )
        # One dtype contract for every env, so learners can scan over any of them.
        return (
            obs.astype(jnp.float32),
            state,
            jnp.asarray(reward, jnp.float32),
            jnp.asarray(done, jnp.bool_),
            info,
        )

    @abstractmethod
    def reset_env(self, key: jax.Array, params: ParamsT) -> tuple[jax.Array, StateT]:
        """Concrete reset; see `reset`."""

    @abstractmethod
    def step_env(
        self, key: jax.Array, state: StateT, action: jax.Array, params: ParamsT
    ) -> tuple[jax.Array, StateT, jax.Array, jax.Array, Info]:
        """Concrete step; see `step`. `action` is int32 []."""

    @property
    @abstractmethod
    def num_actions(self) -> int:
        """Number of discrete actions."""

    @property
    @abstractmethod
    def obs_size(self) -> int:
        """Length of the observation vector."""


def action_decoding(env) -> tuple[int, ...]:
    """Host side: the env action of each network output code (H,H), (H,L), (L,H), (L,L): the
    env's `action_decoding` where it has one, else code c -> action c % num_actions."""
    n = int(env.num_actions)
    if not 1 <= n <= 4:
        raise ValueError(
            f"{type(env).__name__} has {n} actions; a classifier's two action outputs encode at "
            "most 4 (SPEC 2.6)"
        )
    table = getattr(env, "action_decoding", None)
    if table is None:
        return tuple(c % n for c in range(4))
    table = tuple(int(a) for a in table)
    if len(table) != 4 or not all(0 <= a < n for a in table):
        raise ValueError(
            f"{type(env).__name__}.action_decoding must be 4 actions in [0, {n}), got {table}"
        )
    return table


def concrete(value: Any) -> np.ndarray | None:
    """Host side: `value` as a numpy array, or None when it is a tracer (inside jit or vmap)."""
    try:
        return np.asarray(value)
    except jax.errors.TracerArrayConversionError:
        return None


def check_param(
    name: str,
    value: Any,
    ok: Callable[..., np.ndarray | bool],
    allowed: str,
    **related: Any,
) -> None:
    """Host side: raise ValueError unless `ok(value, **related)` holds for every element.

    `allowed` is the range put in the message, e.g. "(0, 1)"; `related` are the other fields the
    range depends on, named in the message too. Skipped when any of the values is traced.
    """
    v = concrete(value)
    others = {k: concrete(r) for k, r in related.items()}
    if v is None or any(r is None for r in others.values()):
        return
    if not np.all(ok(v, **others)):
        context = "".join(f", {k} = {r.tolist()}" for k, r in others.items())
        raise ValueError(f"{name} must be in {allowed}, got {v.tolist()}{context}")
