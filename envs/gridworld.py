"""Continuous grid world (SPEC 5.1-5.3; Boyan & Moore, as used in [P] Sect. 7 and 8).

The agent's true position is (x, y) in [0, 1]^2. Actions move it by `step`: 0 = North (+y),
1 = East (+x), 2 = South (-y), 3 = West (-x), clipped at the walls. Reaching x + y > goal (1.9) ends
the trial with reward 1000; every other move gives 0. The agent perceives a noisy copy of its
position (SPEC 5.1, 8.13).

Exact lattice arithmetic (SPEC 9.2). Adding 0.05 repeatedly in floating point drifts, so that 28
moves from (0.25, 0.25) already satisfy x + y > 1.9, although the true sum is exactly 1.9 there.
Two measures keep the lattice exact:
- each axis is stored as an `anchor` (the start, or the wall last hit) plus an integer `offset` of
  moves, and the position is recomputed as anchor + offset * step, so rounding never accumulates:
  the error stays below ~3e-7 however long the trial (2000 moves at step 0.005);
- the goal test and `optimal_steps` compare x + y against goal + `LATTICE_TOL` (1e-5), far above
  that rounding error, so a lattice point whose true sum equals the threshold is not yet at the
  goal, as in exact arithmetic. The price: true sums within 1e-5 above the threshold also count as
  non-goal. The env and `optimal_steps` share the test, so they always agree.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import Environment, Info, check_param

LATTICE_TOL = 1e-5
PROBE_START = (0.25, 0.25)  # SPEC 1.1 / 5.2: the fixed, far-from-goal probe location
NOISE_MODELS = ("multiplicative", "additive")

# Lattice displacement of each action, in units of `step`, as (dx, dy).
_MOVES = jnp.array([[0, 1], [1, 0], [0, -1], [-1, 0]], jnp.int32)


@struct.dataclass
class GridParams:
    """Grid-world knobs; defaults are [P]'s step-0.05 world (SPEC 5.1).

    - step: move length, in (0, 1).
    - noise: perception-noise bound, in [0, 1); also the probe jitter bound (SPEC 5.2).
    - goal: the trial ends when x + y > goal, in (0, 2 - 2*step], so that every non-goal state can
      gain a full step toward the goal (which `optimal_steps` assumes).
    - reward: paid on reaching the goal.
    - max_steps: trial cap, >= 1 (SPEC 5.1: 200; 5.3: 2000 at step 0.005).
    - noise_model (static): "multiplicative", x~ = clip(x (1 + u), 0, 1), or "additive",
      x~ = clip(x + u, 0, 1), with u ~ U(-noise, noise) per axis per step (SPEC 5.1, 8.13).
    """

    step: float = 0.05
    noise: float = 0.05
    goal: float = 1.9
    reward: float = 1000.0
    max_steps: int = 200
    noise_model: str = struct.field(pytree_node=False, default="multiplicative")

    def validate(self) -> None:
        """Host side: raise ValueError naming the first bad field (concrete values only)."""
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(f"noise_model must be one of {NOISE_MODELS}, got {self.noise_model!r}")
        check_param("step", self.step, lambda v: (v > 0) & (v < 1), "(0, 1)")
        check_param("noise", self.noise, lambda v: (v >= 0) & (v < 1), "[0, 1)")
        check_param("max_steps", self.max_steps, lambda v: v >= 1, "[1, inf)")
        # Slack so that goal = 2 - 2*step itself (1.9 at step 0.05) survives float rounding.
        check_param(
            "goal",
            self.goal,
            lambda v, step: (v > 0) & (v <= 2 - 2 * step + 1e-6),
            "(0, 2 - 2*step]",
            step=self.step,
        )


@struct.dataclass
class GridState:
    """One agent's trial (module docstring: lattice arithmetic).

    - pos: float32 [2], the true (x, y) = anchor + offset * step.
    - anchor: float32 [2], per axis the trial's start or the wall last hit.
    - offset: int32 [2], net moves since the anchor.
    - steps: int32 [], moves made this trial.
    """

    pos: jax.Array
    anchor: jax.Array
    offset: jax.Array
    steps: jax.Array


class GridWorld(Environment[GridState, GridParams]):
    """The continuous grid world. Observations: float32 [2], the perceived (x, y) in [0, 1]."""

    def __init__(self, default_params: GridParams | None = None) -> None:
        super().__init__(GridParams() if default_params is None else default_params)

    # SPEC 2.6: network output codes (H,H), (H,L), (L,H), (L,L) -> N, E, S, W
    action_decoding = (0, 1, 2, 3)

    @property
    def num_actions(self) -> int:
        return 4

    @property
    def obs_size(self) -> int:
        return 2

    def state_at(self, position: jax.Array) -> GridState:
        """A fresh trial state (steps 0) whose true position is exactly `position` (float32 [2])."""
        position = jnp.asarray(position, jnp.float32)
        return GridState(
            pos=position,
            anchor=position,
            offset=jnp.zeros(2, jnp.int32),
            steps=jnp.zeros((), jnp.int32),
        )

    def reset_env(self, key: jax.Array, params: GridParams) -> tuple[jax.Array, GridState]:
        """Uniform start over the non-goal states (SPEC 5.1), by rejection from the unit square."""
        key_start, key_obs = jax.random.split(key)

        def draw(carry: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
            k, _ = carry
            k, sub = jax.random.split(k)
            return k, jax.random.uniform(sub, (2,), jnp.float32)

        # Seeded inside the goal so the loop draws at least once; the goal is 0.5% of the square at
        # the defaults, so the loop almost always stops after one draw.
        _, position = jax.lax.while_loop(
            lambda carry: at_goal(carry[1], params),
            draw,
            (key_start, jnp.ones(2, jnp.float32)),
        )
        return perceive(key_obs, position, params), self.state_at(position)

    def reset_probe(
        self, key: jax.Array, params: GridParams | None = None
    ) -> tuple[jax.Array, GridState]:
        """Start a probe trial (SPEC 1.1, 5.2): (0.25, 0.25) with the TRUE start jittered once.

        The jitter uses the perception-noise model and bound (multiplicative +/-5% by default), so
        `optimal_steps(state.pos)` is 28 or 29 at the defaults. Returns `(obs: float32 [2], state)`.
        """
        params = self.default_params if params is None else params
        self.validate_params(params)
        key_jitter, key_obs = jax.random.split(key)
        position = perceive(key_jitter, jnp.array(PROBE_START, jnp.float32), params)
        return perceive(key_obs, position, params), self.state_at(position)

    def optimal_steps(self, true_position: jax.Array, params: GridParams) -> jax.Array:
        """The module's `optimal_steps` as a method (SPEC 5.2)."""
        return optimal_steps(true_position, params)

    def trial_optimum(self, state: GridState, params: GridParams) -> jax.Array:
        """The optional `envs.base` protocol: the fewest moves to the goal from a trial's start."""
        return optimal_steps(state.pos, params)

    def probe_optimum(self, params: GridParams) -> int:
        """The optional `envs.base` protocol (host side): n* of the unjittered probe start
        (`PROBE_START`): 29 at step 0.05, 281 at 0.005."""
        return int(optimal_steps(jnp.asarray(PROBE_START, jnp.float32), params))

    def step_env(
        self, key: jax.Array, state: GridState, action: jax.Array, params: GridParams
    ) -> tuple[jax.Array, GridState, jax.Array, jax.Array, Info]:
        offset = state.offset + _MOVES[action]
        target = state.anchor + offset.astype(jnp.float32) * params.step
        # A move past a wall lands on the wall, which becomes the axis's new exact anchor.
        hit = (target < 0) | (target > 1)
        anchor = jnp.where(hit, jnp.clip(target, 0.0, 1.0), state.anchor)
        offset = jnp.where(hit, 0, offset)
        position = anchor + offset.astype(jnp.float32) * params.step
        steps = state.steps + 1
        goal = at_goal(position, params)
        truncated = (steps >= params.max_steps) & ~goal
        reward = jnp.where(goal, params.reward, 0.0)
        new_state = GridState(pos=position, anchor=anchor, offset=offset, steps=steps)
        info = {"steps": steps, "truncated": truncated}
        return perceive(key, position, params), new_state, reward, goal | truncated, info


def at_goal(position: jax.Array, params: GridParams) -> jax.Array:
    """Device side: x + y > goal, with the lattice tolerance. position: float32 [..., 2]."""
    return position.sum(-1) > params.goal + LATTICE_TOL


def perceive(key: jax.Array, position: jax.Array, params: GridParams) -> jax.Array:
    """Device side: the noisy reading (SPEC 5.1) of `position` (float32 [2]), within [0, 1]."""
    u = jax.random.uniform(key, (2,), jnp.float32, -params.noise, params.noise)
    if params.noise_model == "multiplicative":
        noisy = position * (1 + u)
    else:
        noisy = position + u
    return jnp.clip(noisy, 0.0, 1.0)


def optimal_steps(true_position: jax.Array, params: GridParams) -> jax.Array:
    """Device side: the fewest moves to the goal, n* = floor((goal - x - y) / step) + 1 (SPEC 5.1).

    true_position: float32 [..., 2]. Returns int32 [...], 0 at the goal. The threshold carries the
    lattice tolerance, so (0.25, 0.25) at step 0.05 gives 29, matching `GridWorld.step`.
    """
    gap = params.goal + LATTICE_TOL - true_position.sum(-1)
    n = jnp.floor(gap / params.step).astype(jnp.int32) + 1
    return jnp.where(gap < 0, 0, n)
