"""Tabular Q-learning baseline (SPEC 6): learned policy, values, determinism, config checks."""

from fractions import Fraction

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.gridworld import PROBE_START, GridParams, GridWorld, at_goal, optimal_steps
from jaxlcs.baselines.qlearning import (
    PairRecord,
    QLearningConfig,
    QLearningResult,
    _choose,
    probe_is_optimal,
    run,
)
from jaxlcs.metrics import time_to_stability

GAMMA = 0.99
LATTICE = GridParams(step=0.25, noise=0.0, goal=1.5, max_steps=50)
# Uniformly random explore moves: Q-learning is off-policy, so this visits every state-action and
# the table converges. (With epsilon = 0.1 and Q = 0 at the start, an action first tried after a
# worse one already holds a positive value is tried again only at rate epsilon/4, and can stay
# behind it for thousands of trials.)
# The readings before issue 38's defaults: exploit trials learn, random ties, the exact-n* rule.
OLD_READING = {"alpha": 0.2, "ties": "random", "exploit_learns": True, "optimal": "exact"}
EXPLORE_ALL = QLearningConfig(policy="epsilon-greedy", epsilon=1.0, **OLD_READING)


class LatticeGrid(GridWorld):
    """Test-only: the real grid dynamics on a noise-free 5 x 5 lattice.

    Trials start on lattice points, so every position the agent reaches is a lattice point and
    each Q cell is exactly one state: a deterministic MDP whose optimum is known in closed form.
    """

    def reset_env(self, key, params):
        def draw(carry):
            k, _ = carry
            k, sub = jax.random.split(k)
            return k, jax.random.randint(sub, (2,), 0, 5).astype(jnp.float32) * params.step

        _, start = jax.lax.while_loop(
            lambda c: at_goal(c[1], params), draw, (key, jnp.ones(2, jnp.float32))
        )
        return start, self.state_at(start)


def _lattice_starts():
    pts = [(i * 0.25, j * 0.25) for i in range(5) for j in range(5)]
    return [p for p in pts if int(optimal_steps(jnp.array(p, jnp.float32), LATTICE)) > 0]


def _greedy_rollout(env, step, q, start, params):
    """Plain-python greedy rollout on the lattice: moves taken from `start` (first argmax).

    step: jitted (state, action) -> env.step(...) outputs.
    """
    state = env.state_at(jnp.array(start, jnp.float32))
    obs = np.array(start, np.float32)
    for _ in range(params.max_steps):
        i, j = (int(v) for v in np.floor(obs / params.step))
        obs, state, _, done, info = step(state, int(np.argmax(q[i * 5 + j])))
        obs = np.asarray(obs)
        if bool(done):
            return int(info["steps"])
    return params.max_steps


LATTICE_ENV = LatticeGrid(LATTICE)
CHUNK = 200  # shared by the lattice runs, so they share one compiled kernel


@pytest.fixture(scope="module")
def lattice_run():
    return LATTICE_ENV, run([0, 1], LATTICE_ENV, LATTICE, EXPLORE_ALL, 600, chunk_trials=CHUNK)


def test_greedy_policy_is_optimal_on_lattice(lattice_run):
    env, res = lattice_run
    starts = _lattice_starts()
    assert len(starts) == 22
    step = jax.jit(lambda s, a: env.step(jax.random.key(0), s, a, LATTICE))
    for seed in range(2):
        for start in starts:
            n_star = int(optimal_steps(jnp.array(start, jnp.float32), LATTICE))
            moves = _greedy_rollout(env, step, res.q[seed], start, LATTICE)
            assert moves == n_star, (seed, start)
    # The probe (0.25, 0.25) is exact without noise: 5 moves, optimal from early on.
    assert res.stabilised.all()
    assert (res.curves.probe_steps[:, -50:] == 5).all()


def test_values_match_discounted_reward(lattice_run):
    # Deterministic MDP: V*(s) = 1000 gamma^(n* - 1); the move into the goal pays 1000 and does not
    # bootstrap (SPEC 6.2), so no value exceeds 1000.
    _, res = lattice_run
    for start in _lattice_starts():
        n_star = int(optimal_steps(jnp.array(start, jnp.float32), LATTICE))
        cell = int(start[0] / 0.25) * 5 + int(start[1] / 0.25)
        for seed in range(2):
            v = res.q[seed, cell].max()
            assert v == pytest.approx(1000 * GAMMA ** (n_star - 1), rel=2e-2), (seed, start)
    assert res.q.max() <= 1000.0


def test_truncation_bootstraps():
    # Trials of one move: a value can reach (0.25, 0.25), 5 moves from the goal, only by
    # bootstrapping across the cap, which is not a terminal state; it then converges to V*.
    params = LATTICE.replace(max_steps=1)
    cfg = QLearningConfig(**{**OLD_READING, "alpha": 0.5})  # uniform exploration (the default)
    res = run([0, 1], LATTICE_ENV, params, cfg, n_trials=1000, chunk_trials=CHUNK)
    far = 1 * 5 + 1  # (0.25, 0.25): n* = 5
    assert res.q[:, far].max(axis=-1) == pytest.approx(1000 * GAMMA**4, rel=5e-2)
    assert (res.curves.exploit_steps == 1).all()


@pytest.mark.parametrize(
    "cfg",
    [QLearningConfig(), QLearningConfig(policy="epsilon-greedy", **OLD_READING)],
    ids=["default", "old-reading"],
)
def test_batched_equals_alone_and_chunked_equals_whole(cfg):
    env, params = envs.make("gridworld")
    batch = run([3, 7, 11], env, params, cfg, n_trials=40, chunk_trials=10)
    alone = run([7], env, params, cfg, n_trials=40, chunk_trials=40)
    for got, want in zip(jax.tree.leaves(batch.curves), jax.tree.leaves(alone.curves), strict=True):
        np.testing.assert_array_equal(got[1], want[0])
    np.testing.assert_array_equal(batch.q[1], alone.q[0])
    assert alone.q.max() > 0  # the compared tables did learn something
    np.testing.assert_array_equal(batch.stability[1], alone.stability[0])
    assert batch.curves.probe_steps.shape == (3, 20)
    assert batch.q.shape == (3, 21 * 21, 4)


@pytest.mark.parametrize(
    ("field", "value", "allowed"),
    [
        ("alpha", 0.0, "(0, 1]"),
        ("alpha", 1.5, "(0, 1]"),
        ("gamma", 0.0, "(0, 1]"),
        ("epsilon", -0.1, "[0, 1]"),
        ("epsilon", float("nan"), "[0, 1]"),
        ("policy", "softmax", "'uniform', 'epsilon-greedy', 'roulette'"),
        ("policy", None, "uniform"),
        ("ties", "last", "'first', 'random'"),
        ("optimal", "fewest", "'unjittered', 'exact'"),
        ("exploit_learns", 1, "bool"),
        ("probe_max_steps", 0, "int >= 1"),
        ("probe_max_steps", 2.5, "int >= 1"),
        ("probe_max_steps", True, "int >= 1"),
    ],
)
def test_bad_config_raises(field, value, allowed):
    with pytest.raises(ValueError, match=field) as err:
        QLearningConfig(**{field: value})
    assert allowed in str(err.value)


def test_bad_trial_counts_raise():
    env, params = envs.make("gridworld")
    for kwargs in ({"n_trials": 3}, {"n_trials": 0}, {"n_trials": 4, "chunk_trials": 5}):
        with pytest.raises(ValueError, match="trials"):
            run([0], env, params, QLearningConfig(), **kwargs)


_CHOOSE = jax.jit(
    jax.vmap(_choose, in_axes=(0, None, None, None, None, None)), static_argnums=(3, 4)
)


def _frequencies(q_row, explore, policy, epsilon, ties="random", n=10000):
    keys = jax.random.split(jax.random.key(0), n)
    actions = _CHOOSE(keys, jnp.asarray(q_row, jnp.float32), explore, policy, ties, epsilon)
    return np.bincount(np.asarray(actions), minlength=4) / n


@pytest.mark.parametrize(
    ("q_row", "explore", "policy", "epsilon", "ties", "expect"),
    [
        # Greedy breaks the N/S tie at random and never takes the others.
        ([5.0, 1.0, 5.0, 0.0], False, "epsilon-greedy", 0.1, "random", [0.5, 0, 0.5, 0]),
        # epsilon-greedy: 1 - eps + eps/4 on the argmax, eps/4 on each other action.
        ([0.0, 7.0, 1.0, 2.0], True, "epsilon-greedy", 0.2, "random", [0.05, 0.85, 0.05, 0.05]),
        # Roulette: proportional to max(Q, 0); uniform when no Q is positive (SPEC 1.6).
        ([1.0, 3.0, -2.0, 0.0], True, "roulette", 0.1, "random", [0.25, 0.75, 0, 0]),
        ([0.0, -1.0, 0.0, 0.0], True, "roulette", 0.1, "random", [0.25, 0.25, 0.25, 0.25]),
        # Uniform: 1/4 each whatever Q holds; epsilon plays no part.
        ([0.0, 7.0, 1.0, 2.0], True, "uniform", 0.0, "first", [0.25, 0.25, 0.25, 0.25]),
        ([9.0, 9.0, -1.0, 9.0], True, "uniform", 0.5, "random", [0.25, 0.25, 0.25, 0.25]),
    ],
)
def test_action_choice_frequencies(q_row, explore, policy, epsilon, ties, expect):
    got = _frequencies(q_row, explore, policy, epsilon, ties)
    np.testing.assert_allclose(got, expect, atol=0.02)


@pytest.mark.parametrize(
    "q_row",
    [[5.0, 1.0, 5.0, 0.0], [0.0, 0.0, 0.0, 0.0], [-3.0, 2.0, 2.0, 2.0], [1.0, 1.0, 1.0, 4.0]],
)
@pytest.mark.parametrize("policy", ["uniform", "epsilon-greedy", "roulette"])
def test_first_ties_take_the_first_maximal_action(q_row, policy):
    # Every greedy choice (explore=False) is the first index holding the row's maximum, by a plain
    # python scan in N, E, S, W order; no draw moves it.
    first = next(i for i, v in enumerate(q_row) if v == max(q_row))
    expect = np.eye(4)[first]
    np.testing.assert_array_equal(_frequencies(q_row, False, policy, 0.3, "first", n=500), expect)
    # epsilon-greedy explore with ties="first": the greedy share lands on that one action.
    if policy == "epsilon-greedy":
        got = _frequencies(q_row, True, policy, 0.2, "first")
        np.testing.assert_allclose(got, 0.05 + 0.8 * expect, atol=0.02)


def _n_star_exact(start, step, goal):
    """Fewest moves from `start` until x + y > goal, in exact rational arithmetic."""
    gap = Fraction(goal) - sum(Fraction(str(c)) for c in start)
    return int(gap // Fraction(str(step))) + 1


def test_probe_is_optimal_rules():
    steps = np.array([29, 28, 30, 29, 28, 29])
    goal = np.array([True, True, True, False, True, True])
    n_star = np.array([29, 29, 30, 29, 28, 28])  # jittered starts' n*
    # exact: at the goal in exactly the jittered n*; unjittered: at the goal within 29 moves.
    np.testing.assert_array_equal(
        probe_is_optimal(steps, goal, n_star, 29, "exact"), [1, 0, 1, 0, 1, 0]
    )
    np.testing.assert_array_equal(
        probe_is_optimal(steps, goal, n_star, 29, "unjittered"), [1, 1, 0, 0, 1, 1]
    )
    with pytest.raises(ValueError, match="rule"):
        probe_is_optimal(steps, goal, n_star, 29, "fewest")


@pytest.mark.parametrize("optimal", ["unjittered", "exact"])
def test_run_scores_probes_by_the_configured_rule(optimal):
    env, params = envs.make("gridworld")
    params = params.replace(max_steps=3000)
    cfg = QLearningConfig(optimal=optimal, probe_max_steps=100)
    res = run([0, 1, 2], env, params, cfg, n_trials=240, chunk_trials=120)
    c = res.curves
    # n* of the unjittered probe start comes from the env's geometry: 29 at step 0.05.
    assert _n_star_exact(PROBE_START, 0.05, "1.9") == 29
    assert (c.probe_unjittered_steps == 29).all()
    exact = c.probe_goal & (c.probe_steps == c.probe_optimal_steps)
    unjittered = c.probe_goal & (c.probe_steps <= 29)
    assert (exact <= unjittered).all()  # n* of a jittered start is 28 or 29
    np.testing.assert_array_equal(c.probe_optimal, exact if optimal == "exact" else unjittered)
    assert c.probe_optimal.any()  # the comparison saw optimal probes
    for rule, want in (("exact", exact), ("unjittered", unjittered)):
        got = res.stability_under(rule)
        for g, w in zip(got, time_to_stability(want), strict=True):
            np.testing.assert_array_equal(g, w)
    np.testing.assert_array_equal(res.stability, res.stability_under(optimal)[0])
    # Probes end at their own cap; greedy exploit trials that loop run to the env's.
    assert c.probe_steps.max() <= 100 and not c.probe_goal.all()
    assert c.exploit_steps.max() == 3000
    assert (c.probe_steps[~c.probe_goal] == 100).all()


def test_unjittered_n_star_follows_the_grid():
    env, params = envs.make("gridworld-small-step")
    res = run([0], env, params, QLearningConfig(), n_trials=2, chunk_trials=2)
    assert _n_star_exact(PROBE_START, 0.005, "1.9") == 281
    assert (res.curves.probe_unjittered_steps == 281).all()


class FixedStart(GridWorld):
    """Test-only: every explore and exploit trial starts at (0.75, 0.75) on LATTICE, where N and E
    reach the goal (x + y > 1.5) in one move and S and W do not."""

    def reset_env(self, key, params):
        start = jnp.array([0.75, 0.75], jnp.float32)
        return start, self.state_at(start)


@pytest.mark.parametrize("exploit_learns", [False, True])
def test_exploit_learns(exploit_learns):
    # One pair of one-move trials at alpha = 1: the explore move sets Q = 1000 on N or E when it
    # takes one (S, W: gamma * max Q(s') = 0). The greedy exploit move (first ties) takes N, or E
    # when the explore move found E, so it reaches the goal; if it learns, Q(s, N or E) = 1000.
    env = FixedStart(LATTICE)
    params = LATTICE.replace(max_steps=1)
    cfg = QLearningConfig(alpha=1.0, exploit_learns=exploit_learns)
    res = run(list(range(40)), env, params, cfg, n_trials=2, chunk_trials=2)
    row = res.q[:, 3 * 5 + 3]  # the start cell
    assert (res.curves.exploit_steps == 1).all()
    assert set(np.unique(row)) <= {0.0, 1000.0}
    assert (row[:, 2:] == 0).all()  # S and W never pay
    assert ((row > 0).sum(axis=1) <= 1).all()
    learnt = row.max(axis=1) == 1000.0
    if exploit_learns:
        assert learnt.all()
    else:
        # Only the explore move can have learnt: about half the seeds took N or E.
        assert 0.2 < learnt.mean() < 0.8
    assert (res.q.sum(axis=(1, 2)) == row.sum(axis=1)).all()  # nothing else changed


def test_stability_counted_over_explore_trials_by_hand():
    """stability_under(rule, "explore"): probe k that opens the streak counts k, not 2k + 1."""
    pairs = 60
    steps = np.full((2, pairs), 29)
    steps[0, :4] = 200  # seed 0: probes 0-3 miss, 4-59 take 29 moves (optimal when n* is 29)
    steps[1, :9] = 200  # seed 1: probes 0-8 miss, 9-59 take 29 moves
    n_star = np.full((2, pairs), 29)
    n_star[1, 9:] = 28  # seed 1's jittered starts need 28: optimal by the unjittered rule only
    goal = steps < 200
    fill = np.zeros((2, pairs), np.int32)
    curves = PairRecord(
        explore_steps=fill,
        exploit_steps=fill,
        exploit_optimal_steps=fill,
        probe_steps=steps,
        probe_optimal_steps=n_star,
        probe_unjittered_steps=np.full((2, pairs), 29),
        probe_goal=goal,
        probe_optimal=goal,
    )
    res = QLearningResult(np.array([0, 1]), curves, None, None, None)
    # By hand: seed 0's streak opens at probe 4, i.e. trial 2*4 + 1 = 9 or explore trial 4;
    # seed 1's at probe 9 (trial 19, explore trial 9) by the unjittered rule, none by the exact.
    for count, want in (("all", [9, 19]), ("explore", [4, 9])):
        t, ok = res.stability_under("unjittered", count)
        np.testing.assert_array_equal(t, want)
        assert ok.all()
    t, ok = res.stability_under("exact", "explore")
    np.testing.assert_array_equal(t, [4, -1])
    np.testing.assert_array_equal(ok, [True, False])
    with pytest.raises(ValueError, match="count must be one of"):
        res.stability_under("exact", "learning")
