"""Mountain car (SPEC 5.4, 9.3): step-by-step parity with gymnasium's MountainCar-v0, which is the
independent reference here, plus [P]'s goal, start and scaling rules checked against numpy."""

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.mountain_car import MountainCar, MountainCarParams

LEFT, NONE, RIGHT = 0, 1, 2
STEPS = 500

ENV, PARAMS = envs.make("mountain-car")


@jax.jit
def rollout(params: MountainCarParams, state, actions: jax.Array):
    """Apply `actions` [T]; per step ((x, x_lo, v, v_lo), obs, reward, done, info)."""

    def one(state, action):
        obs, state, reward, done, info = ENV.step(jax.random.PRNGKey(0), state, action, params)
        pair = (state.position, state.position_lo, state.velocity, state.velocity_lo)
        return state, (pair, obs, reward, done, info)

    return jax.lax.scan(one, state, actions)[1]


def gym_reference(x0: float, v0: float, actions: np.ndarray) -> np.ndarray:
    """(x, v) float64 [T, 2] after each action, from gymnasium's own step."""
    env = gym.make("MountainCar-v0").unwrapped
    env.reset(seed=0)
    env.state = np.array([x0, v0], np.float64)
    out = []
    for a in actions:
        env.step(int(a))
        out.append([float(env.state[0]), float(env.state[1])])
    return np.array(out)


def action_sequences() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "right": np.full(STEPS, RIGHT),
        "left": np.full(STEPS, LEFT),
        "none": np.full(STEPS, NONE),
        "alternate": np.tile([LEFT, RIGHT], STEPS // 2),
        "bang_bang_20": (np.arange(STEPS) // 20 % 2) * 2,
        "random": rng.integers(0, 3, STEPS),
    }


@pytest.mark.parametrize("sequence", sorted(action_sequences()))
def test_parity_with_gymnasium(sequence: str) -> None:
    actions = action_sequences()[sequence]
    keys = jax.random.split(jax.random.PRNGKey(11), 4)
    starts = [ENV.reset(k, PARAMS)[1] for k in keys]
    starts.append(ENV.state_at(-1.15, -0.06))  # hits the left wall: v is zeroed there
    starts.append(ENV.state_at(0.45, 0.06))  # runs into the right wall
    visited = []
    for start in starts:
        ref = gym_reference(float(start.position), float(start.velocity), actions)
        pairs, obs, reward, done, info = rollout(PARAMS, start, jnp.asarray(actions))
        x_hi, x_lo, v_hi, v_lo = (np.asarray(a, np.float64) for a in pairs)
        np.testing.assert_allclose(x_hi + x_lo, ref[:, 0], rtol=0, atol=1e-6)
        np.testing.assert_allclose(v_hi + v_lo, ref[:, 1], rtol=0, atol=1e-6)
        # The float32 fields alone are that state rounded to float32.
        np.testing.assert_allclose(x_hi, ref[:, 0], rtol=0, atol=1e-6)
        np.testing.assert_allclose(v_hi, ref[:, 1], rtol=0, atol=1e-6)
        # [P]'s goal x > 0.5 with r = 1000, and the [A] cap of 1000 (not reached in 500 steps).
        goal = ref[:, 0] > 0.5
        np.testing.assert_array_equal(done, goal)
        np.testing.assert_array_equal(reward, np.where(goal, 1000.0, 0.0))
        assert not np.asarray(info["truncated"]).any()
        np.testing.assert_array_equal(info["steps"], np.arange(1, STEPS + 1))
        # Observations: (x, v) scaled to [0, 1] per axis (SPEC 5.4).
        scaled = np.stack([(ref[:, 0] + 1.2) / 1.8, (ref[:, 1] + 0.07) / 0.14], -1)
        np.testing.assert_allclose(obs, scaled, atol=1e-6)
        visited.append(ref)
    visited = np.concatenate(visited)
    # Both walls were hit, so the clipping and the v = 0 rule were compared too.
    assert np.any((visited[:, 0] == -1.2) & (visited[:, 1] == 0.0))
    if sequence in ("right", "none", "bang_bang_20"):
        assert np.any(visited[:, 0] == 0.6)


def test_reset_draws_papers_start_and_scales_obs() -> None:
    keys = jax.random.split(jax.random.PRNGKey(5), 4096)
    obs, state = jax.jit(jax.vmap(ENV.reset, in_axes=(0, None)))(keys, PARAMS)
    x, v = np.asarray(state.position, np.float64), np.asarray(state.velocity, np.float64)
    # [P]: x ~ U[-1.2, 0.5), v ~ U[-0.07, 0.07], not gym's start.
    assert (x >= -1.2).all() and (x < 0.5).all()
    assert (np.abs(v) <= 0.07).all()
    assert x.min() < -1.19 and x.max() > 0.49 and v.min() < -0.069 and v.max() > 0.069
    assert abs(x.mean() - (-0.35)) < 0.03 and abs(v.mean()) < 0.003
    np.testing.assert_array_equal(state.steps, 0)
    np.testing.assert_array_equal(state.position_lo, 0.0)
    scaled = np.stack([(x + 1.2) / 1.8, (v + 0.07) / 0.14], -1)
    np.testing.assert_allclose(obs, scaled, atol=1e-6)
    assert ((np.asarray(obs) >= 0) & (np.asarray(obs) <= 1)).all()


def test_cap_sets_truncated_and_done() -> None:
    assert PARAMS.max_steps == 1000  # SPEC 5.4 [A]
    short = PARAMS.replace(max_steps=5)
    # Resting at the valley floor with no push never reaches the goal.
    _, _, reward, done, info = rollout(short, ENV.state_at(-0.5236, 0.0), jnp.full(5, NONE))
    np.testing.assert_array_equal(done, [False] * 4 + [True])
    np.testing.assert_array_equal(info["truncated"], [False] * 4 + [True])
    np.testing.assert_array_equal(reward, 0.0)


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_steps", 0),
        ("goal_position", 0.7),
        ("goal_position", -1.3),
        ("start_low", -1.3),
        ("start_high", 0.6),
        ("start_high", -1.2),
        ("start_speed", -0.01),
        ("start_speed", 0.08),
        ("force", 0.0),
        ("gravity", -0.0025),
        ("max_speed", 0.0),
        ("min_position", 0.6),
    ],
)
def test_bad_params_raise_naming_the_field(field: str, value: float) -> None:
    bad = MountainCarParams().replace(**{field: value})
    with pytest.raises(ValueError, match=f"^{field} "):
        MountainCar(bad)
    with pytest.raises(ValueError, match=f"^{field} "):
        ENV.reset(jax.random.PRNGKey(0), bad)
