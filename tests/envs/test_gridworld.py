"""Grid world (SPEC 5.1-5.3, 9.2): expected values come from the paper, from exact lattice counts,
or from float64 numpy written here, never from the env itself."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.gridworld import GridParams, GridWorld, optimal_steps

N, E, S, W = 0, 1, 2, 3

# One env object, params passed explicitly, so the jitted helpers compile once per shape.
ENV = GridWorld()
PARAMS = {name: envs.make(name)[1] for name in ("gridworld", "gridworld-small-step")}
n_star_of = jax.jit(optimal_steps)


@jax.jit
def rollout(params: GridParams, state, actions: jax.Array):
    """Apply `actions` [T] in turn; per-step (pos [T, 2], reward, done, truncated, steps)."""

    def one(state, xs):
        key, action = xs
        _, state, reward, done, info = ENV.step(key, state, action, params)
        return state, (state.pos, reward, done, info["truncated"], info["steps"])

    keys = jax.random.split(jax.random.PRNGKey(0), actions.shape[0])
    return jax.lax.scan(one, state, (keys, actions))[1]


@partial(jax.jit, static_argnums=1)
def uniform_starts(params: GridParams, n: int) -> jax.Array:
    """True start positions [n, 2] of n fresh trials."""
    keys = jax.random.split(jax.random.PRNGKey(1), n)
    return jax.vmap(ENV.reset, in_axes=(0, None))(keys, params)[1].pos


def exact_mean_optimal_steps(step: float, goal: float = 1.9) -> float:
    """E[n*] under a uniform start on {x + y <= goal}, by quadrature over s = x + y (float64).

    s has density s on [0, 1] and 2 - s on [1, 2]; n*(s) = floor((goal - s) / step) + 1.
    """
    s = (np.arange(4_000_000) + 0.5) * (goal / 4_000_000)
    density = np.where(s <= 1, s, 2 - s)
    n_star = np.floor((goal - s) / step) + 1
    return float((n_star * density).sum() / density.sum())


@pytest.mark.parametrize(
    "name, paper_mean, paper_tol",
    [("gridworld", 18.6, 0.1), ("gridworld-small-step", 181.4, 1.0)],
)
def test_mean_optimal_steps_matches_paper(name: str, paper_mean: float, paper_tol: float) -> None:
    params = PARAMS[name]
    starts = uniform_starts(params, 200_000)
    # Starts avoid the goal (SPEC 5.1), up to the documented 1e-5 lattice tolerance band.
    assert not np.any(np.asarray(starts, np.float64).sum(-1) > 1.9 + 1e-5)
    n_star = np.asarray(n_star_of(starts, params), np.float64)
    mean, se = n_star.mean(), n_star.std() / np.sqrt(n_star.size)
    assert abs(mean - paper_mean) < paper_tol
    # Uniformity: the sample mean agrees with the exact integral within 5 standard errors.
    assert abs(mean - exact_mean_optimal_steps(float(params.step))) < 5 * se


def test_optimal_steps_counts_moves_in_float64() -> None:
    # Smallest n with s + n * step > 1.9, counted one move at a time in float64, at random
    # (non-lattice) positions and at the goal.
    params = GridParams()
    rng = np.random.default_rng(0)
    pos = rng.uniform(0, 1, (500, 2))
    s = pos.sum(-1)
    # Keep clear of the lattice tolerance band (within 1e-5 above a goal crossing; see gridworld).
    moves = (1.9 - s) / 0.05
    pos = pos[(s <= 1.9) & (np.abs(moves - np.round(moves)) > 1e-3)]
    s = pos.sum(-1)
    expected = np.zeros(len(s), int)
    while np.any(s + expected * 0.05 <= 1.9):
        expected += s + expected * 0.05 <= 1.9
    np.testing.assert_array_equal(n_star_of(jnp.asarray(pos, jnp.float32), params), expected)
    assert int(n_star_of(jnp.array([0.96, 0.96]), params)) == 0
    assert int(n_star_of(jnp.array([1.0, 1.0]), params)) == 0


@pytest.mark.parametrize(
    "name, order",
    [
        ("gridworld", "alternate"),
        ("gridworld", "east_first"),
        ("gridworld", "north_first"),
        ("gridworld-small-step", "alternate"),
    ],
)
def test_lattice_moves_from_quarter_point_are_exact(name: str, order: str) -> None:
    # SPEC 9.2: from exactly (0.25, 0.25), x + y = 0.5 + k * step, which equals 1.9 (not > 1.9)
    # after k = 1.4 / step moves, so the goal is first reached on move 1.4 / step + 1 (29 or 281).
    params = PARAMS[name]
    k_goal = round(1.4 / float(params.step)) + 1
    east = (k_goal + 1) // 2
    actions = {
        "alternate": [N, E] * east,
        "east_first": [E] * east + [N] * east,
        "north_first": [N] * east + [E] * east,
    }[order][:k_goal]
    # The first `east` moves along one axis must stay inside the square for this order.
    assert 0.25 + east * float(params.step) <= 1.0 + 1e-12
    pos, reward, done, truncated, steps = rollout(
        params, ENV.state_at(jnp.array([0.25, 0.25])), jnp.array(actions)
    )
    done = np.asarray(done)
    assert not done[: k_goal - 1].any()
    assert done[k_goal - 1] and not truncated[k_goal - 1]
    np.testing.assert_array_equal(reward[: k_goal - 1], 0.0)
    assert reward[k_goal - 1] == 1000.0
    assert steps[k_goal - 1] == k_goal
    assert int(n_star_of(jnp.array([0.25, 0.25]), params)) == k_goal
    # No drift either: the final position is the exact lattice point, to float32 rounding.
    n_east = actions.count(E)
    expected = [0.25 + n_east * float(params.step), 0.25 + (k_goal - n_east) * float(params.step)]
    np.testing.assert_allclose(pos[-1], expected, atol=3e-7)


def test_actions_move_in_compass_directions() -> None:
    params = PARAMS["gridworld"]
    start = ENV.state_at(jnp.array([0.5, 0.5]))
    expected = {N: [0.5, 0.55], E: [0.55, 0.5], S: [0.5, 0.45], W: [0.45, 0.5]}
    for action, target in expected.items():
        pos = rollout(params, start, jnp.array([action]))[0]
        np.testing.assert_allclose(pos[0], target, atol=1e-7)


def test_walls_clip_and_become_exact_anchors() -> None:
    params = PARAMS["gridworld"]
    start = ENV.state_at(jnp.array([0.02, 0.97]))
    pos = rollout(params, start, jnp.array([W, W, N, N, E, S]))[0]
    np.testing.assert_allclose(
        pos,
        [[0.0, 0.97], [0.0, 0.97], [0.0, 1.0], [0.0, 1.0], [0.05, 1.0], [0.05, 0.95]],
        atol=1e-7,
    )
    pos = rollout(params, ENV.state_at(jnp.array([0.03, 0.01])), jnp.array([S, W, E, N]))[0]
    np.testing.assert_allclose(pos, [[0.03, 0.0], [0.0, 0.0], [0.05, 0.0], [0.05, 0.05]], atol=1e-7)


def test_cap_sets_truncated_and_done() -> None:
    params = PARAMS["gridworld"]
    cap = int(params.max_steps)
    assert cap == 200  # SPEC 5.1
    _, reward, done, truncated, steps = rollout(
        params, ENV.state_at(jnp.array([0.1, 0.1])), jnp.full(cap, S)
    )
    assert not np.asarray(done[: cap - 1]).any() and not np.asarray(truncated[: cap - 1]).any()
    assert done[cap - 1] and truncated[cap - 1] and reward[cap - 1] == 0.0
    np.testing.assert_array_equal(steps, np.arange(1, cap + 1))
    # Reaching the goal on the capped move is a success, not a truncation.
    short = params.replace(max_steps=29)
    _, reward, done, truncated, _ = rollout(
        short, ENV.state_at(jnp.array([0.25, 0.25])), jnp.array([N, E] * 14 + [N])
    )
    assert done[-1] and not truncated[-1] and reward[-1] == 1000.0
    assert PARAMS["gridworld-small-step"].max_steps == 2000  # SPEC 5.3


@pytest.mark.parametrize("model", ["multiplicative", "additive"])
def test_perception_noise_is_bounded_and_clipped(model: str) -> None:
    params = GridParams(noise_model=model)
    points = jnp.array([[0.0, 0.0], [1.0, 0.3], [0.5, 0.5], [0.02, 0.98], [0.7, 0.05]])
    keys = jax.random.split(jax.random.PRNGKey(3), 1024)

    @jax.jit
    def observe(point):
        step = jax.vmap(ENV.step, in_axes=(0, None, None, None))
        # One move, then compare the reading with the new true position.
        obs, state, *_ = step(keys, ENV.state_at(point), S, params)
        return obs, state.pos

    for point in points:
        obs, pos = (np.asarray(a, np.float64) for a in observe(point))
        assert ((obs >= 0) & (obs <= 1)).all()
        bound = 0.05 * pos if model == "multiplicative" else np.full_like(pos, 0.05)
        deviation = np.abs(obs - pos)
        assert (deviation <= bound + 1e-6).all()
        # The noise is drawn per axis per step and reaches its bound where the walls allow it.
        room = np.maximum(np.minimum(bound, pos), np.minimum(bound, 1 - pos))
        assert (deviation.max(0) >= 0.9 * room).all()
        inside = (bound[0] > 0).all() and ((pos[0] > 0) & (pos[0] < 1)).all()
        if inside:
            assert np.corrcoef(obs[:, 0], obs[:, 1])[0, 1] ** 2 < 0.05
            assert len(np.unique(obs[:, 0])) > 500


def test_probe_start_is_jittered_quarter_point() -> None:
    params = PARAMS["gridworld"]
    keys = jax.random.split(jax.random.PRNGKey(4), 1024)
    probe = jax.jit(jax.vmap(ENV.reset_probe, in_axes=(0, None)))
    obs, state = probe(keys, params)
    true = np.asarray(state.pos, np.float64)
    assert ((true >= 0.25 * 0.95 - 1e-7) & (true <= 0.25 * 1.05 + 1e-7)).all()
    # The jitter moves the TRUE start: n* is 28 or 29 (SPEC 5.2), both seen, from 0.5 -/+ x + y.
    n_star = np.asarray(n_star_of(state.pos, params))
    s = true.sum(-1)
    clear = np.abs(s - 0.5) > 1e-4  # away from the lattice tolerance band just above 0.5
    assert clear.mean() > 0.95
    np.testing.assert_array_equal(n_star[clear], np.where(s > 0.5, 28, 29)[clear])
    assert set(np.unique(n_star)) == {28, 29}
    assert (np.abs(np.asarray(obs) - true) <= 0.05 * true + 1e-6).all()
    np.testing.assert_array_equal(state.steps, 0)
    _, exact = ENV.reset_probe(jax.random.PRNGKey(0), params.replace(noise=0.0))
    np.testing.assert_array_equal(exact.pos, [0.25, 0.25])


def _probe_moves(key: jax.Array, threshold: float, oracle: bool, params: GridParams):
    """Moves a two-action policy takes from a jittered probe start (and n* there): N once x is
    past `threshold` (the true x with `oracle`, else the noisy reading), E before."""
    k0, key = jax.random.split(key)
    obs, state = ENV.reset_probe(k0, params)

    def body(c, k):
        obs, state, done, moves = c
        x = state.pos[0] if oracle else obs[0]
        action = jnp.where(x >= threshold, N, E)
        obs2, state2, _, end, _ = ENV.step_env(k, state, action, params)
        keep = lambda new, old: jnp.where(done, old, new)  # noqa: E731
        state = jax.tree.map(keep, state2, state)
        return (keep(obs2, obs), state, done | end, moves + ~done), None

    init = (obs, state, jnp.asarray(False), jnp.asarray(0))
    (_, _, done, moves), _ = jax.lax.scan(body, init, jax.random.split(key, 60))
    n_star = optimal_steps(ENV.reset_probe(k0, params)[1].pos, params)
    return moves, n_star, done


probe_moves = jax.jit(jax.vmap(_probe_moves, in_axes=(0, None, None, None)), static_argnums=2)


def test_every_probe_start_can_be_solved_in_n_star_moves() -> None:
    """The probe's optimum is reachable from each jittered start (SPEC 5.2), also from the
    readings alone. The start is off the lattice, so a move into a wall gains less than a step
    and, for some starts, costs a move: the policy must stop moving E before x reaches the wall.

    - oracle: E while the true x + step <= 1, then N; it never moves into a wall;
    - perception: N once the reading x~ >= (1 - step)(1 - noise) = 0.9025, E while below. A
      reading can exceed that only from x >= 0.9025 / 1.05 (an early N costs nothing), and from
      x >= 1 - step every reading does, so it never moves E into the wall. 20000 starts: all
      optimal (scratch check); E into the wall from x >= 0.95 would cost a move for half the
      starts (those with x0 > 0.25, so the x-wall is a partial step away after 14 moves)."""
    params = PARAMS["gridworld"]
    keys = jax.random.split(jax.random.PRNGKey(11), 2000)
    moves, n_star, done = probe_moves(keys, 1 - params.step + 1e-6, True, params)
    assert bool(done.all())
    assert set(np.unique(n_star)) == {28, 29}
    np.testing.assert_array_equal(moves, n_star)
    perceived = (1 - params.step) * (1 - params.noise)
    moves, n_star, done = probe_moves(keys, perceived, False, params)
    assert bool(done.all())
    np.testing.assert_array_equal(moves, n_star)
    # Moving E up to the wall (threshold past 1 - step) wastes a move from 45% of these starts.
    moves, n_star, _ = probe_moves(keys, 0.999, True, params)
    late = np.asarray(moves > n_star).mean()
    assert 0.3 < late < 0.7


def test_vmap_over_params_runs_both_step_sizes() -> None:
    batch = GridParams(
        step=jnp.array([0.05, 0.005]),
        noise=jnp.array([0.0, 0.0]),
        goal=jnp.array([1.9, 1.9]),
        reward=jnp.array([1000.0, 1000.0]),
        max_steps=jnp.array([200, 2000]),
    )
    ENV.validate_params(batch)
    state = jax.vmap(lambda _: ENV.state_at(jnp.array([0.5, 0.5])))(jnp.arange(2))
    keys = jax.random.split(jax.random.PRNGKey(0), 2)
    obs, *_ = jax.jit(jax.vmap(ENV.step, in_axes=(0, 0, None, 0)))(keys, state, E, batch)
    np.testing.assert_allclose(obs, [[0.55, 0.5], [0.505, 0.5]], atol=1e-7)
    np.testing.assert_array_equal(n_star_of(jnp.array([0.25, 0.25]), batch), [29, 281])


@pytest.mark.parametrize(
    "field, value",
    [
        ("step", 0.0),
        ("step", 1.0),
        ("step", -0.05),
        ("noise", -0.01),
        ("noise", 1.0),
        ("max_steps", 0),
        ("goal", 0.0),
        ("goal", 1.95),
        ("noise_model", "gaussian"),
    ],
)
def test_bad_params_raise_naming_the_field(field: str, value: object) -> None:
    bad = GridParams().replace(**{field: value})
    with pytest.raises(ValueError, match=f"^{field} "):
        GridWorld(bad)
    with pytest.raises(ValueError, match=f"^{field} "):
        GridWorld().reset(jax.random.PRNGKey(0), bad)
    with pytest.raises(ValueError, match=f"^{field} "):
        GridWorld().reset_probe(jax.random.PRNGKey(0), bad)
