"""Device-side N-XCSF pieces against hand-computed values and the host references."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlcs import ga, networks, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import empty, legal_links, live_links, random_networks, weights_hash


def _pop_with(n: int, config: XCSFConfig, n_inputs: int = 2, n_actions: int = 4, seed: int = 0):
    """A population whose first n slots hold random alive classifiers of numerosity 1."""
    pop = empty(config, n_inputs, n_actions)
    net, rates = random_networks(jax.random.PRNGKey(seed), n, config, n_inputs)
    put = lambda a, r: a.at[:n].set(r)  # noqa: E731
    return pop.replace(
        net=jax.tree.map(put, pop.net, net),
        rates=put(pop.rates, rates),
        num=put(pop.num, jnp.ones(n, jnp.int32)),
        alive=put(pop.alive, jnp.ones(n, bool)),
        fitness=put(pop.fitness, jnp.full(n, 0.01)),
        as_size=put(pop.as_size, jnp.ones(n)),
    )


@pytest.mark.parametrize("kernel", ["xla", "native"])
def test_update_set_matches_hand_computation(kernel):
    cfg = XCSFConfig(net="mlp", N=10, update_kernel=kernel)
    pop = _pop_with(3, cfg)
    pop = pop.replace(num=pop.num.at[1].set(2))
    in_set = jnp.zeros(pop.capacity, bool).at[jnp.array([0, 1])].set(True)
    x = jnp.array([0.5, 0.2])
    new = xcsf.update_set(pop, in_set, x, jnp.float32(1000.0), cfg)
    # By hand: exp 0 -> 1; p = 0; x~ = (1, .5, .2), |x~|^2 = 1.29; w = .2 * 1000 * x~ / 1.29, so the
    # new prediction is .2 * 1000 = 200. MAM rate 1/exp = 1: eps = |1000 - 200| = 800 and as = the
    # set's numerosity 1 + 2 = 3. kappa equal for both (same error), so kappa' = num / 3.
    xt = np.array([1.0, 0.5, 0.2])
    np.testing.assert_allclose(new.pred_w[0], 0.2 * 1000 * xt / 1.29, rtol=1e-5)
    np.testing.assert_allclose(new.exp[:3], [1, 1, 0])
    np.testing.assert_allclose(new.error[:2], [800, 800], rtol=1e-5)
    np.testing.assert_allclose(new.as_size[:3], [3, 3, 1], rtol=1e-6)
    np.testing.assert_allclose(new.fitness[0], 0.01 + 0.2 * (1 / 3 - 0.01), rtol=1e-5)
    np.testing.assert_allclose(new.fitness[1], 0.01 + 0.2 * (2 / 3 - 0.01), rtol=1e-5)
    assert float(new.fitness[2]) == pytest.approx(0.01)  # not in the set
    np.testing.assert_array_equal(new.pred_w[2], 0.0)


@pytest.mark.parametrize("kernel", ["xla", "native"])
def test_update_set_error_before_the_prediction_update(kernel):
    # xcsf's order: the error is measured against the prediction before the NLMS step. With the
    # first test's numbers: p = 0 before, so eps = |1000 - 0| = 1000 (not 800), and the
    # weights move as before.
    cfg = XCSFConfig(net="mlp", N=10, update_kernel=kernel, error_order="before_prediction")
    pop = _pop_with(3, cfg)
    in_set = jnp.zeros(pop.capacity, bool).at[jnp.array([0, 1])].set(True)
    new = xcsf.update_set(pop, in_set, jnp.array([0.5, 0.2]), jnp.float32(1000.0), cfg)
    np.testing.assert_allclose(new.error[:3], [1000, 1000, 0], rtol=1e-6)
    xt = np.array([1.0, 0.5, 0.2])
    np.testing.assert_allclose(new.pred_w[1], 0.2 * 1000 * xt / 1.29, rtol=1e-5)


@pytest.mark.parametrize("kernel", ["xla", "native"])
def test_update_set_uses_beta_after_mam_and_accuracy_threshold(kernel):
    cfg = XCSFConfig(net="mlp", N=10, update_kernel=kernel)
    pop = _pop_with(1, cfg)
    pop = pop.replace(
        exp=pop.exp.at[0].set(10.0),
        error=pop.error.at[0].set(4.0),
        pred_w=pop.pred_w.at[0].set(jnp.array([100.0, 0.0, 0.0])),
        fitness=pop.fitness.at[0].set(0.5),
        as_size=pop.as_size.at[0].set(2.0),
    )
    in_set = jnp.zeros(pop.capacity, bool).at[0].set(True)
    new = xcsf.update_set(pop, in_set, jnp.array([0.0, 0.0]), jnp.float32(101.0), cfg)
    # x~ = (1, 0, 0): p 100 -> 100 + .2 * 1 = 100.2; eps = 4 + .2 (|101 - 100.2| - 4) = 3.36 < 5,
    # so kappa = 1 and kappa' = 1: F = .5 + .2 (1 - .5) = .6; as = 2 + .2 (1 - 2) = 1.8.
    np.testing.assert_allclose(new.pred_w[0, 0], 100.2, rtol=1e-6)
    np.testing.assert_allclose(new.error[0], 3.36, rtol=1e-5)
    np.testing.assert_allclose(new.fitness[0], 0.6, rtol=1e-6)
    np.testing.assert_allclose(new.as_size[0], 1.8, rtol=1e-6)


def test_prediction_array_and_action_choice():
    p = jnp.array([10.0, 30.0, 5.0, 100.0, 7.0])
    f = jnp.array([1.0, 3.0, 1.0, 1.0, 2.0])
    match = jnp.array([True, True, True, False, True])
    act = jnp.array([0, 0, 2, 1, 3])
    pa, present = xcsf.prediction_array(p, f, match, act, 4)
    np.testing.assert_allclose(pa, [(10 + 90) / 4, 0.0, 5.0, 7.0], rtol=1e-6)
    np.testing.assert_array_equal(present, [True, False, True, True])
    keys = jax.random.split(jax.random.PRNGKey(0), 4000)
    greedy = jax.vmap(lambda k: xcsf.choose_action(k, pa, present, jnp.bool_(False)))(keys)
    assert set(np.asarray(greedy).tolist()) == {0}
    rou = np.asarray(jax.vmap(lambda k: xcsf.choose_action(k, pa, present, jnp.bool_(True)))(keys))
    freq = np.bincount(rou, minlength=4) / rou.size
    expect = np.array([25.0, 0.0, 5.0, 7.0]) / 37.0
    tol = 5 * np.sqrt(expect * (1 - expect) / rou.size) + 1e-9
    assert np.all(np.abs(freq - expect) <= tol), (freq, expect)
    # Ties in exploit are broken at random among the tied actions only.
    tie_pa = jnp.array([3.0, 3.0, 1.0, 3.0])
    tie = np.asarray(
        jax.vmap(lambda k: xcsf.choose_action(k, tie_pa, jnp.ones(4, bool), jnp.bool_(False)))(keys)
    )
    counts = np.bincount(tie, minlength=4)
    assert counts[2] == 0 and min(counts[[0, 1, 3]]) > 1100


def test_deletion_votes_match_host_reference():
    cfg = XCSFConfig(net="snn", N=10)
    pop = _pop_with(6, cfg)
    rng = np.random.default_rng(3)
    pop = pop.replace(
        as_size=pop.as_size.at[:6].set(jnp.asarray(rng.uniform(1, 5, 6), jnp.float32)),
        num=pop.num.at[:6].set(jnp.array([1, 2, 1, 3, 1, 1], jnp.int32)),
        fitness=pop.fitness.at[:6].set(jnp.array([0.5, 0.001, 0.2, 0.9, 0.0001, 0.3])),
        exp=pop.exp.at[:6].set(jnp.array([100.0, 100, 10, 100, 100, 60])),
    )
    host = ga.deletion_votes(
        np.asarray(pop.as_size),
        np.asarray(pop.num),
        np.asarray(pop.fitness),
        np.asarray(pop.exp),
        np.asarray(pop.alive),
        cfg.theta_del,
        cfg.delta,
    )
    np.testing.assert_allclose(xcsf.deletion_votes(pop, cfg), host, rtol=1e-5)


def test_delete_until_full_bounds_numerosity():
    cfg = XCSFConfig(net="mlp", N=5)
    pop = _pop_with(7, cfg, n_actions=4)  # capacity 9, sum num 7 > N
    out = xcsf.delete_until_full(pop, jax.random.PRNGKey(1), cfg.N, cfg)
    assert int(out.num.sum()) == 5
    np.testing.assert_array_equal(out.alive, out.num > 0)


@pytest.mark.parametrize("net", ["snn", "mlp"])
def test_cover_fills_every_action_with_matching_advocates(net):
    cfg = XCSFConfig(net=net, N=20)
    pop = empty(cfg, 2, 4)
    x = jnp.array([0.3, 0.7])
    table = xcsf.decode_table("gridworld")
    match, act = xcsf.match_and_act(pop.net, pop.alive, x, table, cfg)
    pop, match, act, failed, born = xcsf.cover(
        pop, jax.random.PRNGKey(0), x, match, act, jnp.float32(0), table, 4, cfg
    )
    assert not bool(failed)
    np.testing.assert_array_equal(born, pop.alive)  # every classifier was born here
    assert set(np.asarray(act)[np.asarray(match)].tolist()) == {0, 1, 2, 3}
    # The inserted classifiers really match x and advocate what [M] says (re-evaluated).
    m2, a2 = xcsf.match_and_act(pop.net, pop.alive, x, table, cfg)
    np.testing.assert_array_equal(m2, match)
    np.testing.assert_array_equal(np.asarray(a2)[np.asarray(m2)], np.asarray(act)[np.asarray(m2)])
    assert int(pop.num.sum()) == 4 and np.all(
        np.asarray(pop.fitness)[np.asarray(pop.alive)] == 0.01
    )


def test_cover_reports_failure_when_tries_run_out():
    # One candidate network advocates one action at most, so with a single try of one candidate
    # at least three of the four actions stay uncovered.
    cfg = XCSFConfig(net="mlp", N=20, cover_batch=1, cover_max_tries=1)
    pop = empty(cfg, 2, 4)
    x = jnp.array([0.3, 0.7])
    table = xcsf.decode_table("gridworld")
    match, act = xcsf.match_and_act(pop.net, pop.alive, x, table, cfg)
    _, _, _, failed, _ = xcsf.cover(
        pop, jax.random.PRNGKey(0), x, match, act, jnp.float32(0), table, 4, cfg
    )
    assert bool(failed)


def test_cover_inactive_does_nothing():
    cfg = XCSFConfig(net="mlp", N=20)
    pop = empty(cfg, 2, 4)
    x = jnp.array([0.3, 0.7])
    table = xcsf.decode_table("gridworld")
    match, act = xcsf.match_and_act(pop.net, pop.alive, x, table, cfg)
    out, _, _, failed, born = xcsf.cover(
        pop, jax.random.PRNGKey(0), x, match, act, jnp.float32(0), table, 4, cfg, active=False
    )
    assert not bool(failed) and not np.any(np.asarray(born)) and int(out.num.sum()) == 0


def test_insert_offspring_merges_identical_and_inserts_new():
    cfg = XCSFConfig(net="snn", N=8)
    pop = _pop_with(4, cfg)
    net_rows = jax.tree.map(lambda a: jnp.stack([a[jnp.array([1, 2])]]), pop.net)
    # Offspring 0: an exact copy of classifier 1 -> merges. Offspring 1: classifier 2 with one
    # weight changed -> a new macroclassifier.
    w = net_rows.weights.at[0, 1, 0, 0].set(0.123)
    en = net_rows.enabled.at[0, 1, 0, 0].set(True)
    net_rows = net_rows.replace(weights=w, enabled=en)
    rates = jnp.stack([pop.rates[jnp.array([1, 2])]])
    pred_w = jnp.zeros((1, 2, 3))
    params = jnp.tile(jnp.array([0.0, 0.001, 1.0, 5.0]), (1, 2, 1))
    valid = jnp.ones((1, 2), bool)
    out, born = _insert_offspring(
        pop, jax.random.PRNGKey(0), net_rows, rates, pred_w, params, valid, cfg, False
    )
    np.testing.assert_array_equal(np.asarray(out.num)[:6], [1, 2, 1, 1, 1, 0])
    np.testing.assert_array_equal(np.asarray(born)[:6], [False] * 4 + [True, False])
    assert float(out.net.weights[4, 0, 0]) == pytest.approx(0.123)
    assert float(out.ts[4]) == 5.0 and float(out.fitness[4]) == pytest.approx(0.001)


@pytest.mark.parametrize("net_kind", ["snn", "mlp"])
def test_identical_by_hash_equals_comparing_everyone(net_kind):
    """`identical(..., rows=)` hashes the weights and compares only the candidates; its result
    must be the every-classifier comparison's masked by `rows`: offspring with an alive twin, a
    dead twin only, twins differing in one weight or one link, a weight of -0.0 against 0.0,
    many twins (one compared per round), and with and without the rates."""
    cfg = XCSFConfig(net=net_kind, max_hidden=4)
    n = 300
    net, rates = random_networks(jax.random.PRNGKey(3), n, cfg, 2, n_hidden=2)
    crowd = 13
    net = jax.tree.map(lambda a: a.at[200 : 200 + crowd].set(a[200]), net)  # many twins of 200
    rates = rates.at[200 : 200 + crowd].set(rates[200])
    net = net.replace(weights=net.weights.at[7, 0, 0].set(0.0))
    alive = jnp.ones(n, bool).at[11].set(False).at[205].set(False)
    pick = jnp.array([5, 11, 7, 30, 40, 200, 9])
    rows = jax.tree.map(lambda a: a[pick], net)
    rows = rows.replace(
        weights=rows.weights.at[2, 0, 0].set(-0.0).at[3, 0, 1].add(0.125),
        enabled=rows.enabled.at[4, 0, 0].set(~rows.enabled[4, 0, 0]),
    )
    rates_rows = rates[pick].at[6, 0].mul(2.0)  # offspring 6 differs in its rates only
    for r, rr in ((None, None), (rates, rates_rows)):
        want = alive[:, None] & xcsf.identical(net, r, rows, rr)  # every classifier compared
        got = jax.jit(lambda a, r=r, rr=rr: xcsf.identical(net, r, rows, rr, rows=a))(alive)
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
        hits = {tuple(h) for h in np.argwhere(np.asarray(got)).tolist()}
        assert {(5, 0), (7, 2), (200, 5)} <= hits  # twins, -0.0 == 0.0, the crowded one
        assert not any(c == 11 for c, _ in hits)  # a dead twin does not count
        assert sum(q == 5 for _, q in hits) == crowd - 1  # all alive twins, over several rounds
        assert not any(q in (1, 3, 4) for _, q in hits)
        assert any(q == 6 for _, q in hits) == (r is None)
    # Under vmap over seeds (the runner's insert), each seed gets its own result.
    alive2 = jnp.stack([alive, alive.at[200:].set(False)])
    got = jax.vmap(lambda a: xcsf.identical(net, None, rows, None, rows=a))(alive2)
    want = alive2[:, :, None] & xcsf.identical(net, None, rows, None)[None]
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    # With a seed, one seed of a seed-batched population (Run._insert_at), its hashes given or not.
    other = jax.tree.map(lambda a: a[::-1], net)
    batched = jax.tree.map(lambda a, b: jnp.stack([a, b]), other, net)
    for s, pop_net, r in ((0, other, rates[::-1]), (1, net, rates)):
        for hashes in (None, weights_hash(pop_net.weights)):
            got = jax.jit(
                lambda a, s, r=r, h=hashes: xcsf.identical(
                    batched, r, rows, rates_rows, rows=a, hashes=h, seed=s
                )
            )(alive, jnp.int32(s))
            want = alive[:, None] & xcsf.identical(pop_net, r, rows, rates_rows)
            np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert np.asarray(got).any()


def test_weights_hash_is_kept_with_the_networks():
    """Population.whash is weights_hash(net.weights): jax and numpy agree, -0.0 hashes as 0.0,
    `replace(net=...)` recomputes it unless given, and `identical` with the held hashes equals
    hashing afresh. A stale hash would hide a twin (SPEC 1.15), so the writes keep it."""
    cfg = XCSFConfig(net="mlp", N=20, max_hidden=4)
    pop = _pop_with(12, cfg)
    w = np.asarray(pop.net.weights)
    np.testing.assert_array_equal(np.asarray(pop.whash), weights_hash(w))
    np.testing.assert_array_equal(np.asarray(weights_hash(pop.net.weights)), weights_hash(w))
    assert int(pop.whash[15]) == 0  # an empty slot's zero weights
    signed = np.where(w == 0.0, -0.0, w)
    np.testing.assert_array_equal(weights_hash(signed), weights_hash(w))
    changed = pop.net.replace(weights=pop.net.weights.at[3, 0, 0].add(0.5))
    moved = pop.replace(net=changed)
    assert int(moved.whash[3]) != int(pop.whash[3])
    np.testing.assert_array_equal(np.asarray(moved.whash)[4:], np.asarray(pop.whash)[4:])
    kept = pop.replace(net=changed, whash=pop.whash)  # an explicit whash is taken as given
    assert int(kept.whash[3]) == int(pop.whash[3])
    rows = jax.tree.map(lambda a: a[jnp.array([3, 5])], pop.net)
    got = xcsf.identical(pop.net, None, rows, None, rows=pop.alive, hashes=pop.whash)
    want = xcsf.identical(pop.net, None, rows, None, rows=pop.alive)
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))
    assert bool(got[3, 0]) and bool(got[5, 1])
    with pytest.raises(ValueError, match="row_hash"):
        xcsf.write_row(pop, 0, None, pop.rates[0], pop.pred_w[0], 0.0, 0.0, 1.0, 0.0)


def _insert_one_by_one(pop, key, net_rows, rates_rows, pred_w_rows, params, valid, cfg, merge):
    """Reference for `insert_offspring`: every offspring compared afresh with the population as
    it is at that moment (SPEC 1.15), then written, then deletion after each event's pair."""
    born = jnp.zeros_like(pop.alive)
    for e in range(valid.shape[0]):
        for j in range(2):
            row = jax.tree.map(lambda a, e=e, j=j: a[e, j], net_rows)
            same = _first_identical(pop, row, rates_rows[e, j] if merge else None)
            if not bool(valid[e, j]):
                continue
            if same >= 0:
                pop = pop.replace(num=pop.num.at[same].add(1))
                continue
            slot = int(xcsf.first_free(pop.alive))
            err, fit, as_size, ts = (params[e, j, k] for k in range(4))
            pop = _write_row(
                pop, slot, row, rates_rows[e, j], pred_w_rows[e, j], err, fit, as_size, ts
            )
            born = born.at[slot].set(True)
        key, sub = jax.random.split(key)
        pop = _delete_until_full(pop, sub, cfg.N, cfg)
    return pop, born & pop.alive


def _first_identical(pop, row, rates_row) -> int:
    """The first alive classifier equal to the row element for element (numpy), else -1."""
    eq = np.asarray(pop.alive).copy()
    for a, r in zip(jax.tree.leaves(pop.net), jax.tree.leaves(row), strict=True):
        eq &= np.all((np.asarray(a) == np.asarray(r)).reshape(eq.size, -1), axis=1)
    if rates_row is not None:
        eq &= np.all(np.asarray(pop.rates) == np.asarray(rates_row), axis=1)
    return int(np.argmax(eq)) if eq.any() else -1


# Jitted once for the trials below (eagerly, every call of the loops would compile anew).
_write_row = jax.jit(xcsf.write_row)
_delete_until_full = jax.jit(xcsf.delete_until_full, static_argnums=(2, 3))
_insert_offspring = jax.jit(xcsf.insert_offspring, static_argnums=(7, 8))


@pytest.mark.parametrize("merge_rates", [False, True])
def test_insert_offspring_equals_comparing_each_offspring_afresh(merge_rates):
    # Offspring that copy population members, copy each other (within and across events),
    # differ by one weight, or are invalid, under deletion pressure (N = 6 with 6 alive), so
    # slots freed by one event's deletions are reused by the next event's offspring.
    cfg = XCSFConfig(net="snn", N=6)
    for trial in range(4):
        pop = _pop_with(6, cfg, seed=trial)
        pop = pop.replace(exp=pop.exp.at[:6].set(30.0), fitness=pop.fitness.at[3].set(1e-4))
        rng = np.random.default_rng(trial)
        n_events = 3
        src = rng.integers(0, 6, size=(n_events, 2))
        net_rows = jax.tree.map(lambda a, src=src: a[jnp.asarray(src)], pop.net)
        rates = pop.rates[jnp.asarray(src)]
        w = np.array(net_rows.weights)
        en = np.array(net_rows.enabled)
        w[0, 1] = w[0, 0]  # the pair of event 0 are twins
        en[0, 1] = en[0, 0]
        rates = rates.at[0, 1].set(rates[0, 0])
        w[1, 0, 0, 0] = 0.321  # a new network, copied by event 2's first offspring
        en[1, 0, 0, 0] = True
        w[2, 0], en[2, 0] = w[1, 0], en[1, 0]
        rates = rates.at[2, 0].set(rates[1, 0])
        if trial % 2:  # rates that differ: a merge only when rates do not count
            rates = rates.at[2, 0, 0].multiply(1.5)
        net_rows = net_rows.replace(weights=jnp.asarray(w), enabled=jnp.asarray(en))
        pred_w = jnp.asarray(rng.normal(size=(n_events, 2, 3)), jnp.float32)
        params = jnp.tile(jnp.array([0.0, 0.002, 2.0, 7.0]), (n_events, 2, 1))
        valid = jnp.asarray(rng.random((n_events, 2)) < 0.85)
        key = jax.random.PRNGKey(trial)
        args = (key, net_rows, rates, pred_w, params, valid, cfg, merge_rates)
        got, got_born = _insert_offspring(pop, *args)
        want, want_born = _insert_one_by_one(pop, *args)
        for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(got_born), np.asarray(want_born))
        assert int(got.num.sum()) <= cfg.N


def test_random_networks_respect_layout():
    for net in ("snn", "mlp"):
        cfg = XCSFConfig(net=net, N=10, initial_hidden=3, max_hidden=5, birth_link_p=0.5)
        nets, rates = random_networks(jax.random.PRNGKey(2), 64, cfg, 2)
        live = live_links(jnp.asarray(legal_links(net, 2, 5)), nets.node_alive, 2)
        assert not np.any(np.asarray(nets.enabled & ~live))
        assert np.all(np.asarray(nets.weights)[~np.asarray(nets.enabled)] == 0)
        assert np.all(np.asarray(nets.node_alive.sum(-1)) == 3)
        r = np.asarray(rates)
        assert np.all((r > 0) & (r <= 1))
        if net == "snn":
            assert np.all(np.asarray(nets.weights) >= 0)


def _spiking_population_and_state(n: int, seed: int):
    """n random spiking networks (3 of 5 hidden alive) and membranes advanced by one evaluation
    on a random input, so that states differ between classifiers."""
    cfg = XCSFConfig(net="snn", N=n, initial_hidden=3, max_hidden=5)
    net, _ = random_networks(jax.random.PRNGKey(seed), n, cfg, 2)
    state = networks.initial_state("snn", n, 2, cfg)
    _, state = networks.evaluate("snn", net, jnp.array([0.4, 0.9]), state, cfg)
    return cfg, net, state


@pytest.mark.parametrize("n_rows", [0, 1, 7, 64, 150])
def test_evaluate_rows_equals_evaluating_everyone_on_those_rows(n_rows):
    # 150 rows take three rounds of MEMBER_CHUNK = 64; 0 rows take none.
    cfg, net, state = _spiking_population_and_state(300, seed=n_rows)
    rows = np.zeros(300, bool)
    rows[np.random.default_rng(n_rows).choice(300, n_rows, replace=False)] = True
    x = jnp.array([0.65, 0.15])
    high, new = xcsf.evaluate_rows(net, x, state, jnp.asarray(rows), cfg)
    full_high, full_new = networks.evaluate("snn", net, x, state, cfg)
    np.testing.assert_array_equal(np.asarray(high)[rows], np.asarray(full_high)[rows])
    assert not np.asarray(high)[~rows].any()
    leaves = (jax.tree.leaves(t) for t in (new, full_new, state))
    for a, b, old in zip(*leaves, strict=True):
        np.testing.assert_array_equal(np.asarray(a)[rows], np.asarray(b)[rows])
        np.testing.assert_array_equal(np.asarray(a)[~rows], np.asarray(old)[~rows])


def test_evaluate_rows_and_evaluate_if_under_vmap_over_seeds():
    # Seeds with different row counts (so different numbers of rounds) and one seed whose
    # predicate is False: each seed gets its own result.
    cfg, net, state = _spiking_population_and_state(200, seed=3)
    nets = jax.tree.map(lambda a: jnp.stack([a, a[::-1]]), net)
    states = jax.tree.map(lambda a: jnp.stack([a, a[::-1]]), state)
    rows = jnp.zeros((2, 200), bool).at[0, :5].set(True).at[1, 10:140].set(True)
    x = jnp.array([[0.3, 0.3], [0.8, 0.1]])
    high, new = jax.vmap(lambda n, x, s, r: xcsf.evaluate_rows(n, x, s, r, cfg))(
        nets, x, states, rows
    )
    pred = jnp.array([True, False])
    high_if, new_if = jax.vmap(lambda p, n, x, s: xcsf.evaluate_if(p, n, x, s, cfg))(
        pred, nets, x, states
    )
    for i in range(2):
        one = jax.tree.map(lambda a, i=i: a[i], (nets, states))
        r = np.asarray(rows[i])
        h, st = networks.evaluate("snn", one[0], x[i], one[1], cfg)
        np.testing.assert_array_equal(np.asarray(high[i])[r], np.asarray(h)[r])
        np.testing.assert_array_equal(np.asarray(new.membrane[i])[r], np.asarray(st.membrane)[r])
        if bool(pred[i]):
            np.testing.assert_array_equal(np.asarray(high_if[i]), np.asarray(h))
            np.testing.assert_array_equal(np.asarray(new_if.membrane[i]), np.asarray(st.membrane))
        else:
            assert not np.asarray(high_if[i]).any()
            np.testing.assert_array_equal(
                np.asarray(new_if.membrane[i]), np.asarray(one[1].membrane)
            )
