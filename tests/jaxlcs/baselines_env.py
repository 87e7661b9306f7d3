"""Test helper: how a uniformly random policy fares in an environment, from the env alone (no
learner code), for learning thresholds."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import envs


def random_policy_steps(env_name: str, cap: int, n_starts: int = 2000, seed: int = 123):
    """Moves per trial [n_starts] of uniformly random actions from the env's own starts, at most
    `cap` (the env's trial cap must be >= cap for the count to mean steps-to-goal)."""
    env, params = envs.make(env_name)

    def rollout(key):
        k0, key = jax.random.split(key)
        _, s = env.reset(k0, params)

        def body(carry, _):
            s, key, done, n = carry
            key, ka, ks = jax.random.split(key, 3)
            a = jax.random.randint(ka, (), 0, env.num_actions)
            _, s2, _, d, _ = env.step(ks, s, a, params)
            s = jax.tree.map(lambda a, b: jnp.where(done, a, b), s, s2)
            return (s, key, done | d, n + (~done)), None

        init = (s, key, jnp.bool_(False), 0)
        (_, _, _, n), _ = jax.lax.scan(body, init, None, length=cap)
        return n

    keys = jax.random.split(jax.random.PRNGKey(seed), n_starts)
    return np.asarray(jax.jit(jax.vmap(rollout))(keys))
