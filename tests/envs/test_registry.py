"""`envs.make` and the shared Environment contract (base.py), for every registered name."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.gridworld import GridWorld

NAMES = ["gridworld", "gridworld-small-step", "mountain-car"]
BATCH = 1024


def test_known_names() -> None:
    assert set(NAMES) <= set(envs.known())
    assert set(envs.known()) == set(envs.REGISTRY)


def test_unknown_name_lists_the_known_ones() -> None:
    with pytest.raises(ValueError, match="gridwrold") as err:
        envs.make("gridwrold")
    for name in envs.known():
        assert name in str(err.value)


def test_a_registry_entry_is_all_make_needs(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(
        envs.REGISTRY, "gridworld-noiseless", lambda: GridWorld(envs.GridParams(noise=0.0))
    )
    env, params = envs.make("gridworld-noiseless")
    assert params.noise == 0.0 and "gridworld-noiseless" in envs.known()


def test_paper_params() -> None:
    grid = envs.make("gridworld")[1]
    small = envs.make("gridworld-small-step")[1]
    car = envs.make("mountain-car")[1]
    assert (grid.step, grid.max_steps, grid.noise, grid.goal, grid.reward) == (
        0.05,
        200,
        0.05,
        1.9,
        1000.0,
    )
    assert (small.step, small.max_steps) == (0.005, 2000)
    assert (car.max_steps, car.goal_position, car.reward) == (1000, 0.5, 1000.0)


@pytest.mark.parametrize("name", NAMES)
def test_jit_vmap_over_1024_keys(name: str) -> None:
    env, params = envs.make(name)
    assert env.default_params is params
    keys = jax.random.split(jax.random.PRNGKey(0), BATCH)
    actions = jnp.arange(BATCH) % env.num_actions

    @jax.jit
    def reset_and_step(keys, actions):
        obs0, state = jax.vmap(env.reset, in_axes=(0, None))(keys, params)
        step_keys = jax.vmap(lambda k: jax.random.fold_in(k, 1))(keys)
        out = jax.vmap(env.step, in_axes=(0, 0, 0, None))(step_keys, state, actions, params)
        return obs0, out

    obs0, (obs, state, reward, done, info) = reset_and_step(keys, actions)
    assert obs0.shape == obs.shape == (BATCH, env.obs_size) and obs.dtype == jnp.float32
    assert reward.shape == done.shape == (BATCH,)
    assert reward.dtype == jnp.float32 and done.dtype == jnp.bool_
    assert info["steps"].dtype == jnp.int32 and info["truncated"].dtype == jnp.bool_
    np.testing.assert_array_equal(info["steps"], 1)
    assert ((np.asarray(obs) >= 0) & (np.asarray(obs) <= 1)).all()
    assert len(np.unique(np.asarray(obs0), axis=0)) > BATCH // 2  # keys give different starts
    # Batched equals unbatched: element 7 of the batch, run alone.
    obs0_7, state_7 = jax.jit(env.reset)(keys[7], params)
    obs_7, _, reward_7, done_7, _ = jax.jit(env.step)(
        jax.random.fold_in(keys[7], 1), state_7, actions[7], params
    )
    np.testing.assert_allclose(obs0_7, obs0[7], atol=1e-7)
    np.testing.assert_allclose(obs_7, obs[7], atol=1e-7)
    assert reward_7 == reward[7] and done_7 == done[7]


@pytest.mark.parametrize("name", NAMES)
def test_step_is_pure_and_never_resets(name: str) -> None:
    env, params = envs.make(name)
    capped = params.replace(max_steps=1)
    _, state = jax.jit(env.reset)(jax.random.PRNGKey(3), capped)
    step = jax.jit(env.step)
    key = jax.random.PRNGKey(4)
    first = step(key, state, 1, capped)
    again = step(key, state, 1, capped)
    for a, b in zip(jax.tree.leaves(first), jax.tree.leaves(again), strict=True):
        np.testing.assert_array_equal(a, b)
    assert first[3] and first[4]["steps"] == 1  # done at the cap ...
    after = step(key, first[1], 1, capped)
    assert after[4]["steps"] == 2  # ... and the trial is left to the caller to restart
