"""TCS (SPEC §4): the set logic on hand-built sets, the payoff with both time bases, membranes
that persist within a trial, and the TCS step on hand-built MLP classifiers in the grid world."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.gridworld import GridParams
from jaxlcs import networks, tcs, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, empty, random_networks
from jaxlcs.runner import Run
from tests.jaxlcs.baselines_env import random_policy_steps

KEY = jax.random.PRNGKey(0)


def _mask(*idx, n=6):
    m = np.zeros(n, bool)
    m[list(idx)] = True
    return jnp.asarray(m)


# ------------------------------------------------------------------ resolve (SPEC 4.5-4.7)


def test_all_members_match_continue():
    aset = _mask(0, 1, 2)
    r = tcs.resolve(KEY, aset, _mask(0, 1, 2, 4), jnp.ones(6), jnp.int32(3), 20)
    assert not bool(r.drop) and int(r.reason) == tcs.CONTINUE_ALL
    np.testing.assert_array_equal(r.keep, aset)
    assert not np.any(np.asarray(r.dropped))


def test_no_member_matches_drops_whole_set():
    aset = _mask(0, 1, 2)
    r = tcs.resolve(KEY, aset, _mask(3, 4), jnp.ones(6), jnp.int32(3), 20)
    assert bool(r.drop) and int(r.reason) == tcs.DROP_NONE_MATCH
    np.testing.assert_array_equal(r.dropped, aset)
    assert not np.any(np.asarray(r.keep))


def test_timeout_drops_whole_set_even_if_all_match():
    aset = _mask(0, 1)
    r = tcs.resolve(KEY, aset, aset, jnp.ones(6), jnp.int32(20), 20)
    assert bool(r.drop) and int(r.reason) == tcs.DROP_TIMEOUT
    np.testing.assert_array_equal(r.dropped, aset)
    r = tcs.resolve(KEY, aset, aset, jnp.ones(6), jnp.int32(19), 20)
    assert not bool(r.drop)


def test_forced_drop():
    aset = _mask(0, 1)
    r = tcs.resolve(KEY, aset, aset, jnp.ones(6), jnp.int32(0), 20, force=True)
    assert bool(r.drop) and int(r.reason) == tcs.DROP_FORCED
    np.testing.assert_array_equal(r.dropped, aset)


def test_mixed_set_winner_in_continue_set_continues_with_it():
    aset = _mask(0, 1, 2)
    match = _mask(0, 1)  # [C] = {0, 1}, [D] = {2}
    weight = jnp.array([1.0, 2.0, 0.0, 5.0, 5.0, 5.0])  # the roulette can only pick 0 or 1
    for k in range(20):
        r = tcs.resolve(jax.random.PRNGKey(k), aset, match, weight, jnp.int32(1), 20)
        assert not bool(r.drop) and int(r.reason) == tcs.CONTINUE_SPLIT
        np.testing.assert_array_equal(r.keep, match)


def test_mixed_set_winner_in_drop_set_drops_only_it():
    aset = _mask(0, 1, 2)
    match = _mask(0, 1)
    weight = jnp.array([0.0, 0.0, 3.0, 5.0, 5.0, 5.0])  # only classifier 2, in [D], can win
    for k in range(20):
        r = tcs.resolve(jax.random.PRNGKey(k), aset, match, weight, jnp.int32(1), 20)
        assert bool(r.drop) and int(r.reason) == tcs.DROP_ROULETTE
        np.testing.assert_array_equal(r.dropped, _mask(2))
        assert not np.any(np.asarray(r.keep))


def test_mixed_roulette_follows_the_weights():
    # [C] = {0} with weight 3, [D] = {1} with weight 1 (negative predictions clamp to 0: 2).
    aset = _mask(0, 1, 2)
    match = _mask(0)
    weight = jnp.array([3.0, 1.0, -4.0, 0.0, 0.0, 0.0])
    keys = jax.random.split(KEY, 4000)
    drops = jax.vmap(lambda k: tcs.resolve(k, aset, match, weight, jnp.int32(1), 20).drop)(keys)
    frac = float(np.mean(np.asarray(drops)))
    assert abs(frac - 0.25) < 4 * math.sqrt(0.25 * 0.75 / 4000)


# ------------------------------------------------------------------ reselect (SPEC 4.8)


def test_reselect_removes_non_advocates_exploit_and_explore():
    keep = _mask(0, 1, 2)
    act = jnp.array([1, 1, 0, 0, 2, 3])
    p = jnp.array([10.0, 20.0, 100.0, 500.0, 500.0, 500.0])  # 3..5 are not in the set
    fit = jnp.ones(6)
    a, new = tcs.reselect(KEY, keep, act, p, fit, 4, jnp.asarray(False))
    assert int(a) == 0  # greedy: action 0 (100) beats action 1 (15)
    np.testing.assert_array_equal(new, _mask(2))
    keys = jax.random.split(KEY, 4000)
    acts = jax.vmap(lambda k: tcs.reselect(k, keep, act, p, fit, 4, jnp.asarray(True))[0])(keys)
    frac0 = float(np.mean(np.asarray(acts) == 0))
    assert abs(frac0 - 100 / 115) < 4 * math.sqrt(0.13 * 0.87 / 4000)
    assert set(np.unique(np.asarray(acts)).tolist()) <= {0, 1}


def test_reselect_by_member_weighs_each_advocate():
    """The `tcs_reselection="member"` ablation explores by a roulette over the members on
    F * max(p, 0): with two members advocating action 1 and one action 0, all at p = 10, it picks
    action 0 a third of the time where the paper's per-action roulette (PA 10 each) picks it
    half the time; exploiting, both take the greedy action."""
    keep = _mask(0, 1, 2)
    act = jnp.array([1, 1, 0, 0, 2, 3])
    p = jnp.array([10.0, 10.0, 10.0, 500.0, 500.0, 500.0])  # 3..5 are not in the set
    p_greedy = p.at[2].set(30.0)
    fit = jnp.ones(6)
    keys = jax.random.split(KEY, 4000)
    for by, expected in (("action", 1 / 2), ("member", 1 / 3)):
        acts = jax.vmap(
            lambda k, by=by: tcs.reselect(k, keep, act, p, fit, 4, jnp.asarray(True), by)[0]
        )(keys)
        frac0 = float(np.mean(np.asarray(acts) == 0))
        assert abs(frac0 - expected) < 4 * math.sqrt(expected * (1 - expected) / 4000), by
        a, new = tcs.reselect(KEY, keep, act, p_greedy, fit, 4, jnp.asarray(False), by)
        assert int(a) == 0, by  # PA(0) = 30 beats PA(1) = 10
        np.testing.assert_array_equal(new, _mask(2))
    with pytest.raises(ValueError, match="by"):
        tcs.reselect(KEY, keep, act, p, fit, 4, jnp.asarray(True), "majority")


# ------------------------------------------------------------------ payoff (eq. 7, SPEC 4.3, 4.4)


def test_payoff_formulas():
    assert float(tcs.goal_payoff(jnp.float32(1000), 2, 0.45)) == pytest.approx(
        1000 * math.exp(-0.9), rel=1e-6
    )
    assert float(tcs.drop_payoff(jnp.float32(400), 7, 0.005)) == pytest.approx(
        400 * math.exp(-0.035), rel=1e-6
    )
    assert tcs.optimal_formations(29, 20) == 2 and tcs.optimal_formations(20, 20) == 1


# ------------------------------------------------------------------ the TCS step on hand-built sets

H = 2  # max hidden of the hand-built populations
PRED = 1000.0


def _cfg(**kw):
    base = dict(net="mlp", N=20, tcs=True, max_hidden=H, timeout=20)
    base.update(kw)
    return XCSFConfig(**base)


def _set_row(pop, i, action, *, no_match_above=None, n_above=None, pred=0.0, fitness=0.5):
    """Classifier i: an MLP that advocates `action` (grid code), always matching, or matching
    only while x <= no_match_above, or advocating N (code 0) when x > n_above. One hidden
    neuron steps at the threshold on input 0 (x)."""
    code_bits = {0: (1, 1), 1: (1, 0), 2: (0, 1), 3: (0, 0)}[action]
    t, s = H + N_OUTPUTS, 2 + H
    w = np.zeros((t, s), np.float32)
    en = np.zeros((t, s), bool)
    b = np.zeros(t, np.float32)
    alive = np.zeros(H, bool)
    b[H + 0] = 5.0 if code_bits[0] else -5.0
    b[H + 1] = 5.0 if code_bits[1] else -5.0
    b[H + 2] = -5.0  # don't-match low: matches
    thr = no_match_above if no_match_above is not None else n_above
    if thr is not None:
        alive[0] = True
        w[0, 0], en[0, 0], b[0] = 100.0, True, -100.0 * thr
        target = H + 2 if no_match_above is not None else H + 1
        w[target, 2], en[target, 2], b[target] = 10.0, True, -5.0
    net = pop.net
    net = net.replace(
        weights=net.weights.at[i].set(w),
        enabled=net.enabled.at[i].set(en),
        bias=net.bias.at[i].set(b),
        node_alive=net.node_alive.at[i].set(alive),
    )
    return pop.replace(
        net=net,
        pred_w=pop.pred_w.at[i].set(jnp.array([pred, 0.0, 0.0])),
        fitness=pop.fitness.at[i].set(fitness),
        rates=pop.rates.at[i].set(0.1),
        as_size=pop.as_size.at[i].set(1.0),
        num=pop.num.at[i].set(1),
        alive=pop.alive.at[i].set(True),
    )


@functools.cache
def _kernels(cfg):
    """Kernels and their jitted step per config, shared by the tests (one compile each)."""
    env, _ = envs.make("gridworld")
    k = xcsf.Kernels(env, GridParams(noise=0.0), cfg, probes=False)
    return k, jax.jit(k.step)


def _start(cfg, pop, pos=(0.81, 0.95)):
    """Kernels and a seed state at `pos` (noise-free, exploiting). Rows 2-4 get always-matching
    N, S, W classifiers with p = 0, so every action has an advocate and covering never runs."""
    for i, action in zip((2, 3, 4), (0, 2, 3), strict=True):
        pop = _set_row(pop, i, action)
    k, step = _kernels(cfg)
    s = k.init(jax.random.PRNGKey(1), pop)
    state = k.env.state_at(jnp.asarray(pos))
    s = s.replace(env_state=state, obs=state.pos, mode=jnp.asarray(xcsf.EXPLOIT, jnp.int32))
    return step, s


def _nlms(w, x, payoff, cfg):
    xt = np.concatenate([[cfg.x0], np.asarray(x, np.float64)])
    return np.asarray(w, np.float64) + cfg.eta * (payoff - w @ xt) * xt / (xt @ xt)


@pytest.mark.parametrize("base, t_t", [("formations", 1), ("steps", 3)])
def test_set_keeps_control_to_the_goal_and_gets_the_tcs_payoff(base, t_t):
    # Two always-matching East classifiers: one [M] at (0.81, 0.95), three moves East, goal.
    cfg = _cfg(tcs_time_base=base)
    pop = _set_row(_set_row(empty(cfg, 2, 4), 0, 1, pred=PRED), 1, 1, pred=PRED)
    step, s = _start(cfg, pop)
    reasons, formations = [], []
    for _ in range(3):
        s, out = step(s)
        reasons.append(int(out.reason))
        formations.append(int(out.formations))
    assert bool(out.done) and bool(out.goal) and int(out.steps) == 3
    assert reasons == [-1, tcs.CONTINUE_ALL, tcs.CONTINUE_ALL] and formations == [1, 1, 1]
    payoff = 1000.0 * math.exp(-cfg.phi * t_t)
    want = _nlms(np.array([PRED, 0, 0]), [0.81, 0.95], payoff, cfg)  # at s_A, the start
    for i in (0, 1):
        np.testing.assert_allclose(np.asarray(s.pop.pred_w[i]), want, rtol=1e-5)
        assert float(s.pop.exp[i]) == 1.0
    assert not bool(s.chain) and int(s.formations) == 0  # a new trial starts clean


def test_timeout_forms_a_new_match_set_and_pays_the_dropped_set():
    cfg = _cfg(timeout=2, tcs_time_base="formations")
    pop = _set_row(_set_row(empty(cfg, 2, 4), 0, 1, pred=PRED), 1, 1, pred=PRED)
    step, s = _start(cfg, pop)
    outs = []
    for _ in range(3):
        s_before = s
        s, out = step(s)
        outs.append(out)
    assert [int(o.reason) for o in outs] == [-1, tcs.CONTINUE_ALL, tcs.DROP_TIMEOUT]
    assert int(outs[-1].formations) == 2 and bool(outs[-1].goal)
    # Third step: the dropped set {0, 1} was paid e^(-rho*2) maxPA of the new [M] at (0.91,
    # 0.95) at its s_A (0.81, 0.95); the new [A] is {0, 1} again and then gets the goal payoff.
    pop_b = s_before.pop
    x_new = np.array([cfg.x0, 0.91, 0.95])
    p_new = np.asarray(pop_b.pred_w, np.float64) @ x_new
    # maxPA over the [M] at the new state: classifiers 0, 1 advocate East with p = PRED, the
    # others other actions with p = 0, so max PA = PRED.
    assert np.allclose(p_new[:2], PRED)
    w1 = _nlms(np.array([PRED, 0, 0]), [0.81, 0.95], PRED * math.exp(-cfg.rho * 2), cfg)
    w2 = _nlms(w1, [0.91, 0.95], 1000.0 * math.exp(-cfg.phi * 2), cfg)
    for i in (0, 1):
        np.testing.assert_allclose(np.asarray(s.pop.pred_w[i]), w2, rtol=1e-5)
        assert float(s.pop.exp[i]) == 2.0


def test_split_set_continues_with_the_matching_members():
    # 0 stops matching at x > 0.885 and has p = 0 so it cannot win the roulette; 1 always matches.
    cfg = _cfg()
    pop = _set_row(empty(cfg, 2, 4), 0, 1, no_match_above=0.885, pred=0.0)
    pop = _set_row(pop, 1, 1, pred=PRED)
    step, s = _start(cfg, pop)
    outs = []
    for _ in range(3):
        s, out = step(s)
        outs.append(out)
    assert [int(o.reason) for o in outs] == [-1, tcs.CONTINUE_ALL, tcs.CONTINUE_SPLIT]
    assert bool(outs[-1].goal) and int(outs[-1].formations) == 1
    assert float(s.pop.exp[0]) == 0.0  # left [A] at the split: no update
    assert float(s.pop.exp[1]) == 1.0


def test_split_set_roulette_in_drop_set_pays_only_the_drop_set():
    cfg = _cfg()
    pop = _set_row(empty(cfg, 2, 4), 0, 1, no_match_above=0.885, pred=PRED)
    pop = _set_row(pop, 1, 1, pred=0.0)  # p = 0 at every state: never wins the roulette
    step, s = _start(cfg, pop)
    s, _ = step(s)
    s, _ = step(s)
    s, out = step(s)  # x = 0.91: 0 leaves [C]; the roulette must pick it, in [D]
    assert int(out.reason) == tcs.DROP_ROULETTE and int(out.formations) == 2
    assert float(s.pop.exp[0]) == 1.0  # D = {0} was paid
    # 1 was in [A] but not in D: its only possible update is the goal payoff as a member of the
    # new [A] (every action has p = 0 there, so the greedy tie-break may pick East or not).
    assert float(s.pop.exp[1]) in (0.0, 1.0)
    assert float(s.pop.exp[1]) == 1.0 or not bool(out.goal)


def test_continuing_set_reselects_its_action_and_drops_non_advocates_without_update():
    # 0 advocates East up to x = 0.885 and North beyond, with a higher prediction than 1 (East).
    cfg = _cfg()
    pop = _set_row(empty(cfg, 2, 4), 0, 1, n_above=0.885, pred=2 * PRED)
    pop = _set_row(pop, 1, 1, pred=PRED)
    step, s = _start(cfg, pop, pos=(0.81, 0.90))  # far enough from the goal for one more move
    s, _ = step(s)
    s, out = step(s)
    assert not bool(out.switched) and int(s.action) == 1
    s, out = step(s)  # at x = 0.91 both match; 0 now says North, greedy picks it
    assert int(out.reason) == tcs.CONTINUE_ALL and bool(out.switched)
    assert int(s.action) == 0
    np.testing.assert_array_equal(np.flatnonzero(np.asarray(s.aset)), [0])
    assert not bool(out.done)
    assert float(s.pop.exp[0]) == 0.0 and float(s.pop.exp[1]) == 0.0
    np.testing.assert_allclose(np.asarray(s.env_state.pos), [0.91, 0.95], atol=1e-6)


def test_step_reselects_by_member_under_the_ablation():
    """The step passes config.tcs_reselection to the re-selection. A set of four East
    advocates with equal predictions, one of which turns North at x > 0.885: exploring, the
    "member" ablation keeps East with probability 3/4 (the paper's per-action roulette: 1/2)."""
    cfg = _cfg(tcs_reselection="member")
    pop = _set_row(empty(cfg, 2, 4), 0, 1, n_above=0.885, pred=PRED)
    for i in (1, 5, 6):
        pop = _set_row(pop, i, 1, pred=PRED)
    step, s0 = _start(cfg, pop, pos=(0.81, 0.90))
    s0 = s0.replace(mode=jnp.asarray(xcsf.EXPLORE, jnp.int32))
    trials, north = 400, 0
    for i in range(trials):
        s = s0.replace(key=jax.random.PRNGKey(i))
        for _ in range(3):  # [M] at x = 0.81 (East: the others predict 0), 0.86, then 0.91
            s, out = step(s)
        assert int(out.reason) == tcs.CONTINUE_ALL
        north += int(s.action) == 0
    assert abs(north / trials - 1 / 4) < 4 * math.sqrt(3 / 16 / trials)


# ------------------------------------------------------------------ membranes (SPEC 2.7, 4.1)


@pytest.mark.parametrize("membranes", ["persist", "reset"])
def test_membranes_persist_for_members_only_and_reset_at_trial_start(membranes):
    """SPEC 2.7: a continuing set's members advance one evaluation from their carried membranes,
    everyone else keeps theirs, and a trial ends with fresh ones. Under the "reset" ablation the
    members advance from fresh membranes instead; some step must tell the two apart."""
    cfg = XCSFConfig(
        net="snn", N=60, tcs=True, max_hidden=3, initial_hidden=2, tcs_membranes=membranes
    )
    env, _ = envs.make("gridworld")
    k = xcsf.Kernels(env, GridParams(max_steps=25), cfg, probes=False)
    nets, rates = random_networks(jax.random.PRNGKey(3), 40, cfg, 2)
    pop = empty(cfg, 2, 4)
    n = 40
    pop = pop.replace(
        net=jax.tree.map(lambda full, part: full.at[:n].set(part), pop.net, nets),
        rates=pop.rates.at[:n].set(rates),
        fitness=pop.fitness.at[:n].set(0.1),
        as_size=pop.as_size.at[:n].set(1.0),
        num=pop.num.at[:n].set(1),
        alive=pop.alive.at[:n].set(True),
    )
    s = k.init(jax.random.PRNGKey(4), pop)
    fresh = k.fresh_mem(pop.capacity)
    step = jax.jit(k.step)
    advance = jax.jit(lambda net, x, mem: networks.evaluate("snn", net, x, mem, cfg)[1])
    seen_continue = seen_done = differs = False
    for _ in range(400):
        before = s
        s, out = step(s)
        if bool(out.done):
            seen_done = True
            np.testing.assert_array_equal(s.mem.membrane, fresh.membrane)
            np.testing.assert_array_equal(s.mem.hidden_spikes, fresh.hidden_spikes)
        elif int(out.reason) in (tcs.CONTINUE_ALL, tcs.CONTINUE_SPLIT):
            seen_continue = True
            members = np.asarray(before.aset & before.pop.alive)
            others = ~members & np.asarray(before.pop.alive)
            m_before, m_after = np.asarray(before.mem.membrane), np.asarray(s.mem.membrane)
            np.testing.assert_array_equal(m_after[others], m_before[others])
            # Members advanced by exactly one evaluation from their carried (or fresh) state.
            carried = np.asarray(advance(before.pop.net, before.obs, before.mem).membrane)
            anew = np.asarray(advance(before.pop.net, before.obs, fresh).membrane)
            want = carried if membranes == "persist" else anew
            np.testing.assert_allclose(m_after[members], want[members])
            assert members.any()
            differs |= not np.allclose(carried[members], anew[members])
        if seen_continue and seen_done and differs:
            break
    assert seen_continue and seen_done and differs


def test_non_tcs_config_leaves_tcs_fields_idle():
    cfg = XCSFConfig(net="snn", N=30)
    env, params = envs.make("gridworld")
    k = xcsf.Kernels(env, params, cfg, probes=True)
    s = k.init(KEY, empty(cfg, 2, 4))
    assert s.mem is None
    s, out = jax.jit(k.step)(s)
    assert int(out.reason) == -1 and not bool(s.chain)


@pytest.mark.slow
def test_mountain_car_tcs_reaches_the_goal_far_more_often_than_random():
    # Measured (env alone, 2000 starts, cap 1000): a random policy takes 798 steps on average
    # and 78% of its trials hit the cap; always pushing right, 334 and 30%. SNN-TCS with N = 150
    # over 60 explore + exploit trials measured 269, 276 and 290 steps over its last 10 exploit
    # trials (seeds 0, 1, 2), 10-20% capped. Within so few trials the curve is not yet falling
    # (first 10: 241-330), so the bar is reaching the goal: half the random policy's mean.
    random_steps = random_policy_steps("mountain-car", 1000)
    assert random_steps.mean() > 700
    cfg = XCSFConfig(net="snn", N=150, max_hidden=6, tcs=True, timeout=200)
    res = Run("mountain-car", cfg, seeds=[0], n_trials=60, probes=False).run(progress=False)
    steps = np.asarray(res["seeds"][0]["curves"]["exploit_steps"])
    assert steps[-10:].mean() < 0.5 * random_steps.mean(), (steps[-10:], random_steps.mean())
    formations = np.asarray(res["seeds"][0]["curves"]["exploit_formations"])
    assert np.all(formations >= np.ceil(steps / cfg.timeout))  # a set holds <= timeout steps
