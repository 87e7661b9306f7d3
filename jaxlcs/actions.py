"""Action selection on one seed's population (device side): computed predictions, the
fitness-weighted prediction array and the explore/exploit choice (SPEC 1.4-1.6). `jaxlcs.xcsf`
and `jaxlcs.tcs` both build on it (and `xcsf` re-exports it)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxlcs.numerics import tree_sum


def predict(pred_w: jax.Array, x: jax.Array, x0: float) -> jax.Array:
    """Computed prediction p(s) = w0*x0 + sum_i w_i s_i [C] (eq. 1, SPEC 1.4)."""
    xt = jnp.concatenate([jnp.full((1,), x0, pred_w.dtype), x.astype(pred_w.dtype)])
    return pred_w @ xt


def prediction_array(
    p: jax.Array, fitness: jax.Array, match: jax.Array, act: jax.Array, n_actions: int
) -> tuple[jax.Array, jax.Array]:
    """Fitness-weighted prediction array PA [A] and which actions have advocates [A] (SPEC 1.5)."""
    onehot = (act[:, None] == jnp.arange(n_actions)) & match[:, None]
    # Float sums over the population by `tree_sum`, so a seed's result does not depend on the batch.
    num = tree_sum(jnp.where(onehot, (p * fitness)[:, None], 0.0), axis=0)
    den = tree_sum(jnp.where(onehot, fitness[:, None], 0.0), axis=0)
    present = jnp.any(onehot, axis=0)
    return jnp.where(den > 0, num / jnp.where(den > 0, den, 1.0), 0.0), present


def choose_action(
    key: jax.Array,
    pa: jax.Array,
    present: jax.Array,
    explore: jax.Array,
    selection: str = "roulette",
) -> jax.Array:
    """Explore: roulette on max(PA, 0), uniform if all are 0 (SPEC 1.6 [A]); with `selection`
    "uniform" (config.explore_selection), uniform. Exploit: argmax PA with random tie-breaking.
    Only actions with advocates are eligible."""
    k_roulette, k_tie = jax.random.split(key)
    w = jnp.where(present, jnp.maximum(pa, 0.0), 0.0)
    w = jnp.where((jnp.sum(w) > 0) & (selection == "roulette"), w, present.astype(w.dtype))
    roulette = jax.random.categorical(k_roulette, jnp.log(w))
    best = jnp.max(jnp.where(present, pa, -jnp.inf))
    ties = present & (pa == best)
    greedy = jax.random.categorical(k_tie, jnp.where(ties, 0.0, -jnp.inf))
    return jnp.where(explore, roulette, greedy).astype(jnp.int32)


def max_prediction(pa: jax.Array, present: jax.Array) -> jax.Array:
    """max over actions with advocates of PA (the bootstrap term of the payoff)."""
    return jnp.max(jnp.where(present, pa, -jnp.inf))
