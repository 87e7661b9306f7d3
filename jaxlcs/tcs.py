"""The Temporal Classifier System's set logic and payoff (paper Sect. 8, SPEC §4).

Pure, jittable functions on ONE seed's masks; `jaxlcs.xcsf.Kernels` calls them from its step when
`config.tcs` is True, so TCS and plain N-XCSF are one engine with a switch.

Under TCS an action set [A] keeps control across steps. Each new state is fed to the members of [A]
only: those that still match form the continue set [C], the rest the drop set [D] (SPEC 4.5).
`resolve` decides between continuing and dropping (SPEC 4.6, 4.7), `reselect` picks the action among
the members that continue (SPEC 4.8), and `drop_payoff` / `goal_payoff` are the two halves of
eq. 7, P = e^(-phi t_t) r + e^(-rho t_i) maxP (SPEC 4.3, 4.4, 4.9).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from jaxlcs.actions import choose_action, prediction_array
from jaxlcs.numerics import decay


@struct.dataclass
class Resolution:
    """The outcome of feeding a new state to [A].

    drop: [] bool, the set loses control and a new [M] forms at this state.
    keep: [C] bool, the members that continue (empty when dropping).
    dropped: [C] bool, the set D that awaits the payoff of the next [M] (empty when continuing).
    reason: [] int32, one of CONTINUE_ALL, CONTINUE_SPLIT, DROP_NONE_MATCH, DROP_TIMEOUT,
        DROP_ROULETTE, DROP_FORCED.
    """

    drop: jax.Array
    keep: jax.Array
    dropped: jax.Array
    reason: jax.Array


CONTINUE_ALL, CONTINUE_SPLIT, DROP_NONE_MATCH, DROP_TIMEOUT, DROP_ROULETTE, DROP_FORCED = range(6)
CONTINUES = (CONTINUE_ALL, CONTINUE_SPLIT)  # the reasons under which the set keeps control
REASONS = (
    "continue_all",
    "continue_split",
    "drop_none_match",
    "drop_timeout",
    "drop_roulette",
    "drop_forced",
)
# The reasons that drop the set in control: a TCS trial forms 1 + their count of [M].
DROPS = tuple(r for r in REASONS if r.startswith("drop_"))


def resolve(
    key: jax.Array,
    aset: jax.Array,
    match: jax.Array,
    weight: jax.Array,
    t_i: jax.Array,
    timeout: int,
    force: jax.Array | bool = False,
) -> Resolution:
    """Continue or drop [A] on the new state (SPEC 4.5-4.7).

    aset: [C] the members of [A]; match: [C] which classifiers match the new state; weight: [C] the
    roulette weight F * max(p(s'), 0); t_i: steps since [A]'s [M] formed. `force` drops the whole
    set (a Khepera bump ends the action set, SPEC 5.5).

    [C] = [A] & match, [D] = [A] & ~match. [C] empty, the timeout, or `force`: drop, D = [A].
    Both non-empty: a roulette over [A] on `weight` (uniform over [A] if every weight is 0); a
    winner in [C] continues with [C], a winner in [D] drops with D = [D]. All match: continue.
    """
    c_set = aset & match
    d_set = aset & ~match
    any_c = jnp.any(c_set)
    any_d = jnp.any(d_set)
    winner_in_c = c_set[_roulette(key, aset, weight)]
    force = jnp.asarray(force)
    timed_out = t_i >= timeout
    whole = ~any_c | timed_out | force  # D = [A]
    split_drop = ~whole & any_d & ~winner_in_c  # D = [D]
    drop = whole | split_drop
    dropped = jnp.where(whole, aset, jnp.where(split_drop, d_set, False))
    keep = jnp.where(drop, False, c_set)
    reason = jnp.select(
        [force, ~any_c, timed_out, split_drop, any_d],
        [DROP_FORCED, DROP_NONE_MATCH, DROP_TIMEOUT, DROP_ROULETTE, CONTINUE_SPLIT],
        CONTINUE_ALL,
    ).astype(jnp.int32)
    return Resolution(drop=drop, keep=keep, dropped=dropped, reason=reason)


def _roulette(key: jax.Array, members: jax.Array, weight: jax.Array) -> jax.Array:
    """Index of one of `members` [C] drawn with probability proportional to max(weight, 0),
    uniformly if every such weight is 0."""
    w = jnp.where(members, jnp.maximum(weight, 0.0), 0.0)
    w = jnp.where(jnp.sum(w) > 0, w, members.astype(w.dtype))
    return jax.random.categorical(key, jnp.log(w))


def reselect(
    key: jax.Array,
    keep: jax.Array,
    act: jax.Array,
    p: jax.Array,
    fitness: jax.Array,
    n_actions: int,
    explore: jax.Array,
    by: str = "action",
) -> tuple[jax.Array, jax.Array]:
    """The action of a continuing set whose members may now advocate different actions (SPEC 4.8).

    The per-action fitness-weighted predictions within `keep` choose it (roulette when exploring,
    argmax when exploiting, as `jaxlcs.actions.choose_action`); the members that do not advocate it
    leave the set without joining [D] (they get no update). Returns (action, new set mask).

    `by="member"` (config.tcs_reselection, an ablation, not the paper) explores instead by a
    roulette over the members on F * max(p, 0), the weight of SPEC 4.7, and takes the winner's
    action, so an action's chance grows with how many members advocate it; exploiting is
    unchanged. The paper's per-action roulette weighs an action advocated by one member as much
    as one advocated by many.
    """
    pa, present = prediction_array(p, fitness, keep, act, n_actions)
    action = choose_action(key, pa, present, explore)
    if by == "member":
        by_member = act[_roulette(jax.random.fold_in(key, 1), keep, fitness * p)]
        action = jnp.where(explore, by_member, action).astype(action.dtype)
    elif by != "action":
        raise ValueError(f"by must be 'action' or 'member', got {by!r}")
    return action, keep & (act == action)


def drop_payoff(max_pa: jax.Array, t_i: jax.Array, rho: float) -> jax.Array:
    """Payoff of a dropped set: e^(-rho t_i) maxPA of the next [M] (SPEC 4.3)."""
    return decay(rho, t_i) * max_pa  # e^(-rho t_i), the same in any batch (jaxlcs.numerics)


def goal_payoff(reward: jax.Array, t_t: jax.Array, phi: float) -> jax.Array:
    """Payoff of the set in control at the goal: e^(-phi t_t) r (SPEC 4.4); t_t counts discrete
    steps or [M] formations (config.tcs_time_base, SPEC 8.2)."""
    return decay(phi, t_t) * reward


def optimal_formations(opt_steps: jax.Array, timeout: int) -> jax.Array:
    """The fewest [M] formations that cover n* moves: ceil(n*/timeout) (SPEC 5.2)."""
    return -(-opt_steps // timeout)
