"""Mountain car (SPEC 5.4, 9.3): Sutton's dynamics as in gymnasium's `MountainCar-v0`, [P]'s task.

Actions follow gym: 0 = push left (-force), 1 = no push, 2 = push right (+force). The learner maps
[P]'s spiking outputs onto them: (high, high) = forward -> 2, (low, low) = backward -> 0, and
mixed -> 1.

    v <- clip(v + (a - 1) force - gravity cos(3x), +/-max_speed);  x <- clip(x + v, min, max)
    v <- 0 when x hits the left wall moving left

The goal is x > 0.5 ([P]; gym uses >=) with reward 1000, else 0; the start is x ~ U[-1.2, 0.5),
v ~ U[-0.07, 0.07] ([P], not gym's start); observations are (x, v) scaled to [0, 1].

Precision. Gymnasium steps in float64. Stepping in float32 drifts from it by 5e-6 to 2e-4 within
500 steps (rounding x costs ~6e-8 a step and the valley's dynamics amplify it), which breaks the
1e-6 parity of SPEC 9.3. So the transition runs in float64 inside a scoped `enable_x64` (JAX keeps
x64 off by default; the scope covers only these few ops), and the state stores each float64 value
as a float32 pair (hi, lo) whose sum equals it to ~2^-48 relative. The state stays float32 and
vmaps and scans as usual; parity with gymnasium holds to 1e-12 over 1000 steps. The physical
constants are static params, so they enter the float64 arithmetic as exact python floats, not as
float32 leaves.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import Environment, Info, check_param

try:  # jax >= 0.8 has the scoped x64 switch at top level
    from jax import enable_x64
except ImportError:  # older jax, which pyproject still allows
    from jax.experimental import enable_x64


@struct.dataclass
class MountainCarParams:
    """Mountain-car knobs; defaults are SPEC 5.4 ([P]'s task on gym's dynamics).

    Leaves (vmappable):
    - goal_position: x > goal_position ends the trial, in (min_position, max_position).
    - reward: paid at the goal.
    - max_steps: trial cap, >= 1 (SPEC 5.4 [A]: 1000).
    - start_low, start_high: start position ~ U[start_low, start_high), with
      min_position <= start_low < start_high <= goal_position.
    - start_speed: start velocity ~ U[-start_speed, start_speed], in [0, max_speed].

    Static (gym's physics): force > 0, gravity >= 0, max_speed > 0, min_position < max_position.
    """

    goal_position: float = 0.5
    reward: float = 1000.0
    max_steps: int = 1000
    start_low: float = -1.2
    start_high: float = 0.5
    start_speed: float = 0.07
    force: float = struct.field(pytree_node=False, default=0.001)
    gravity: float = struct.field(pytree_node=False, default=0.0025)
    max_speed: float = struct.field(pytree_node=False, default=0.07)
    min_position: float = struct.field(pytree_node=False, default=-1.2)
    max_position: float = struct.field(pytree_node=False, default=0.6)

    def validate(self) -> None:
        """Host side: raise ValueError naming the first bad field (concrete values only)."""
        check_param("force", self.force, lambda v: v > 0, "(0, inf)")
        check_param("gravity", self.gravity, lambda v: v >= 0, "[0, inf)")
        check_param("max_speed", self.max_speed, lambda v: v > 0, "(0, inf)")
        check_param(
            "min_position",
            self.min_position,
            lambda v, max_position: v < max_position,
            "(-inf, max_position)",
            max_position=self.max_position,
        )
        check_param(
            "goal_position",
            self.goal_position,
            lambda v, min_position, max_position: (v > min_position) & (v < max_position),
            "(min_position, max_position)",
            min_position=self.min_position,
            max_position=self.max_position,
        )
        check_param("max_steps", self.max_steps, lambda v: v >= 1, "[1, inf)")
        check_param(
            "start_low",
            self.start_low,
            lambda v, min_position: v >= min_position,
            "[min_position, inf)",
            min_position=self.min_position,
        )
        # start_high <= goal_position keeps every start a non-goal state (SPEC 5.4).
        check_param(
            "start_high",
            self.start_high,
            lambda v, start_low, goal_position: (v > start_low) & (v <= goal_position),
            "(start_low, goal_position]",
            start_low=self.start_low,
            goal_position=self.goal_position,
        )
        check_param(
            "start_speed",
            self.start_speed,
            lambda v, max_speed: (v >= 0) & (v <= max_speed),
            "[0, max_speed]",
            max_speed=self.max_speed,
        )


@struct.dataclass
class MountainCarState:
    """One car's trial; all float32 [] except steps (int32 []).

    position, velocity: the true state rounded to float32. position_lo, velocity_lo: the float64
    remainder, so the true state is position + position_lo (module docstring). steps: steps taken
    this trial.
    """

    position: jax.Array
    velocity: jax.Array
    position_lo: jax.Array
    velocity_lo: jax.Array
    steps: jax.Array


class MountainCar(Environment[MountainCarState, MountainCarParams]):
    """Mountain car. Observations: float32 [2], ((x + 1.2) / 1.8, (v + 0.07) / 0.14) by default."""

    def __init__(self, default_params: MountainCarParams | None = None) -> None:
        super().__init__(MountainCarParams() if default_params is None else default_params)

    # SPEC 2.6: output codes (H,H), (H,L), (L,H), (L,L) -> +1 (action 2), 0, 0, -1 (action 0)
    action_decoding = (2, 1, 1, 0)

    @property
    def num_actions(self) -> int:
        return 3

    @property
    def obs_size(self) -> int:
        return 2

    def state_at(self, position: jax.Array, velocity: jax.Array) -> MountainCarState:
        """A fresh trial state (steps 0) at exactly float32 `position` and `velocity` (both [])."""
        zero = jnp.zeros((), jnp.float32)
        return MountainCarState(
            position=jnp.asarray(position, jnp.float32),
            velocity=jnp.asarray(velocity, jnp.float32),
            position_lo=zero,
            velocity_lo=zero,
            steps=jnp.zeros((), jnp.int32),
        )

    def reset_env(
        self, key: jax.Array, params: MountainCarParams
    ) -> tuple[jax.Array, MountainCarState]:
        """[P]'s start (SPEC 5.4), not gym's: x ~ U[start_low, start_high), v ~ U[+/-start_speed].

        Returns `(obs: float32 [2], state)`.
        """
        key_x, key_v = jax.random.split(key)
        position = jax.random.uniform(key_x, (), jnp.float32, params.start_low, params.start_high)
        velocity = jax.random.uniform(
            key_v, (), jnp.float32, -params.start_speed, params.start_speed
        )
        state = self.state_at(position, velocity)
        with enable_x64(True):
            obs = _observe(_f64(position), _f64(velocity), params)
        return obs, state

    def step_env(
        self,
        key: jax.Array,
        state: MountainCarState,
        action: jax.Array,
        params: MountainCarParams,
    ) -> tuple[jax.Array, MountainCarState, jax.Array, jax.Array, Info]:
        del key  # the dynamics are deterministic
        with enable_x64(True):
            x = _f64(state.position) + _f64(state.position_lo)
            v = _f64(state.velocity) + _f64(state.velocity_lo)
            # Same operation order as gymnasium, so float64 rounding matches too.
            v = v + ((_f64(action) - 1) * params.force + jnp.cos(3 * x) * (-params.gravity))
            v = jnp.clip(v, -params.max_speed, params.max_speed)
            x = jnp.clip(x + v, params.min_position, params.max_position)
            v = jnp.where((x == params.min_position) & (v < 0), 0.0, v)
            goal = x > _f64(params.goal_position)
            obs = _observe(x, v, params)
            position, position_lo = _split(x)
            velocity, velocity_lo = _split(v)
        steps = state.steps + 1
        truncated = (steps >= params.max_steps) & ~goal
        reward = jnp.where(goal, params.reward, 0.0)
        new_state = MountainCarState(
            position=position,
            velocity=velocity,
            position_lo=position_lo,
            velocity_lo=velocity_lo,
            steps=steps,
        )
        info = {"steps": steps, "truncated": truncated}
        return obs, new_state, reward, goal | truncated, info


def _f64(value: jax.Array) -> jax.Array:
    """Device side, inside `enable_x64`: `value` as float64."""
    return jnp.asarray(value).astype(jnp.float64)


def _split(value: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Device side, inside `enable_x64`: float64 [] -> float32 (hi, lo) with hi + lo ~= value."""
    hi = value.astype(jnp.float32)
    return hi, (value - hi.astype(jnp.float64)).astype(jnp.float32)


def _observe(x: jax.Array, v: jax.Array, params: MountainCarParams) -> jax.Array:
    """Device side, inside `enable_x64`: float64 (x, v) -> float32 [2] in [0, 1] (SPEC 5.4)."""
    span = params.max_position - params.min_position
    scaled = jnp.stack(
        [(x - params.min_position) / span, (v + params.max_speed) / (2 * params.max_speed)]
    )
    return jnp.clip(scaled, 0.0, 1.0).astype(jnp.float32)
