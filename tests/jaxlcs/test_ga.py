"""Host-side GA operators (SPEC 1.12-1.16, §3): invariants, hand-computed cases, and rates.

Genomes are built here from the layout rules of SPEC 2.1-2.3 (not with the code under test), and
the statistical checks compare counts with their binomial expectation, computed from the rates the
offspring carries, within 5 standard deviations.
"""

import dataclasses
import math

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from jaxlcs.config import XCSFConfig
from jaxlcs.ga import (
    Genome,
    deletion_votes,
    genome_equal,
    genome_from_rows,
    mutate,
    offspring_params,
    select_parents,
    should_run_ga,
    stack_genomes,
)

O = 3  # out1, out2, don't-match (SPEC 2.1)
SD = 5.0  # tolerance of the statistical checks, in binomial standard deviations


def _live_mask(kind: str, n_inputs: int, alive: np.ndarray) -> np.ndarray:
    """Legal links with alive endpoints (SPEC 2.2, 2.3): in->hid, hid->out, SNN hid->hid."""
    h = alive.size
    live = np.zeros((h + O, n_inputs + h), bool)
    live[:h, :n_inputs] = alive[:, None]
    live[h:, n_inputs:] = alive[None, :]
    if kind == "snn":
        live[:h, n_inputs:] = alive[:, None] & alive[None, :]
    return live


def _make_genome(
    rng: np.random.Generator,
    kind: str,
    n_inputs: int,
    max_hidden: int,
    alive: np.ndarray,
    link_p: float,
    rates: np.ndarray,
) -> Genome:
    """A canonical random genome: live links on with p = link_p, weights as at birth (SPEC 2.8)."""
    h = max_hidden
    lo = 0.0 if kind == "snn" else -1.0
    enabled = _live_mask(kind, n_inputs, alive) & (rng.random((h + O, n_inputs + h)) < link_p)
    weights = np.where(enabled, rng.uniform(lo, 1.0, enabled.shape), 0.0)
    sign = np.ones(h)
    bias = np.zeros(h + O)
    if kind == "snn":
        sign = np.where(alive & (rng.random(h) < 0.5), -1.0, 1.0)
    else:
        bias_alive = np.concatenate([alive, np.ones(O, bool)])
        bias = np.where(bias_alive, rng.uniform(-1.0, 1.0, h + O), 0.0)
    return Genome(
        weights=weights.astype(np.float32),
        enabled=enabled,
        bias=bias.astype(np.float32),
        node_alive=alive.copy(),
        node_sign=sign.astype(np.float32),
        rates=np.asarray(rates, np.float32),
    )


def _copy(g: Genome) -> Genome:
    return Genome(**{f.name: getattr(g, f.name).copy() for f in dataclasses.fields(g)})


def _assert_valid(g: Genome, kind: str, n_inputs: int, config: XCSFConfig) -> None:
    """Invariants of SPEC 2.1-2.3, 3.2 and the canonical form (population.py)."""
    h = config.max_hidden
    alive = g.node_alive
    assert g.weights.dtype == np.float32 and g.bias.dtype == np.float32
    assert g.rates.dtype == np.float32 and g.node_sign.dtype == np.float32
    assert 1 <= alive.sum() <= h
    # 3.2: rates in [rate_min, 1], a subset of (0, 1].
    assert np.all(g.rates >= config.rate_min) and np.all(g.rates <= 1.0) and np.all(g.rates > 0)
    lo = 0.0 if kind == "snn" else -1.0
    assert np.all(g.weights >= lo) and np.all(g.weights <= 1.0)
    # No input->output link, no MLP hidden->hidden link, no link of a dead neuron.
    assert not g.enabled[h:, :n_inputs].any()
    if kind == "mlp":
        assert not g.enabled[:h, n_inputs:].any()
    assert not g.enabled[:h][~alive].any()
    assert not g.enabled[:, n_inputs:][:, ~alive].any()
    assert not (g.enabled & ~_live_mask(kind, n_inputs, alive)).any()
    # Canonical form: disabled links 0, dead neurons sign +1 and bias 0.
    assert np.all(g.weights[~g.enabled] == 0.0)
    assert np.all(g.node_sign[~alive] == 1.0)
    assert np.all(g.bias[:h][~alive] == 0.0)
    assert np.all(np.isin(g.node_sign, (-1.0, 1.0)))
    if kind == "snn":
        assert np.all(g.bias == 0.0)
    else:
        assert np.all(g.node_sign == 1.0)
        assert np.all(np.abs(g.bias) <= 1.0)


class _ForcedNormals:
    """A Generator whose 3.2 draws N(0,1) are fixed to `z`; every other draw is a real one."""

    def __init__(self, z, seed: int):
        self._z = np.asarray(z, np.float64)
        self._rng = np.random.default_rng(seed)

    def standard_normal(self, size):
        assert size == self._z.size
        return self._z.copy()

    def __getattr__(self, name):
        return getattr(self._rng, name)


@st.composite
def _cases(draw):
    """A random config and canonical genome of either kind, with 1..max_hidden alive neurons."""
    kind = draw(st.sampled_from(["snn", "mlp"]))
    n_inputs = draw(st.integers(1, 6))
    max_hidden = draw(st.integers(1, 8))
    n_alive = draw(st.integers(1, max_hidden))
    rate_min = draw(st.floats(1e-6, 0.2))
    config = XCSFConfig(
        net=kind,
        max_hidden=max_hidden,
        rate_min=rate_min,
        mutation_size=draw(st.floats(0.0, 2.0)),
        mutation_distribution=draw(st.sampled_from(["uniform", "normal"])),
        new_link_p=draw(st.floats(0.0, 1.0)),
    )
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    rate_mode = draw(st.sampled_from(["uniform", "min", "max"]))
    lo = float(np.nextafter(np.float32(rate_min), np.float32(1.0)))
    rates = {"uniform": rng.uniform(lo, 1.0, 4), "min": np.full(4, lo), "max": np.ones(4)}
    alive = np.zeros(max_hidden, bool)
    alive[rng.choice(max_hidden, n_alive, replace=False)] = True
    link_p = draw(st.sampled_from([0.0, 0.5, 1.0]))
    genome = _make_genome(rng, kind, n_inputs, max_hidden, alive, link_p, rates[rate_mode])
    return config, n_inputs, genome, rng


@settings(max_examples=200, deadline=None)
@given(_cases())
def test_offspring_keep_every_invariant_over_generations(case):
    config, n_inputs, genome, rng = case
    kind = config.net
    h = config.max_hidden
    _assert_valid(genome, kind, n_inputs, config)
    for _ in range(6):
        parent = _copy(genome)
        child, rep = mutate(rng, genome, config, n_inputs)
        assert genome_equal(genome, parent)  # the parent is not modified
        _assert_valid(child, kind, n_inputs, config)
        n_parent, n_child = int(parent.node_alive.sum()), int(child.node_alive.sum())
        if rep.construct == "add" and not rep.growth_refused:
            assert n_child == n_parent + 1
            # the lowest free slot [A]
            assert rep.neuron == int(np.flatnonzero(~parent.node_alive)[0])
            assert child.node_alive[rep.neuron]
        elif rep.construct == "remove" and not rep.removal_refused:
            assert n_child == n_parent - 1
            assert parent.node_alive[rep.neuron] and not child.node_alive[rep.neuron]
        else:
            assert np.array_equal(child.node_alive, parent.node_alive)
            assert rep.neuron == -1
        assert rep.growth_refused == (rep.construct == "add" and n_parent == h)
        assert rep.removal_refused == (rep.construct == "remove" and n_parent == 1)
        assert rep.n_weights_mutated <= parent.enabled.sum()
        assert rep.n_links_flipped <= _live_mask(kind, n_inputs, child.node_alive).sum()
        if kind == "snn":
            assert rep.n_biases_mutated == 0
        assert rep.changed == (not genome_equal(child, parent))
        assert rep.network_changed == (
            not genome_equal(child, dataclasses.replace(parent, rates=child.rates))
        )
        genome = child


def _simple(kind="snn", n_inputs=2, max_hidden=5, n_alive=3, rates=(0.3, 0.3, 0.5, 0.3), seed=0):
    rng = np.random.default_rng(seed)
    alive = np.arange(max_hidden) < n_alive
    return _make_genome(rng, kind, n_inputs, max_hidden, alive, 1.0, np.asarray(rates))


def test_genome_equality_and_single_changes():
    g = _simple()
    assert genome_equal(g, _copy(g))
    for name in ("weights", "bias", "node_sign", "rates"):
        other = _copy(g)
        getattr(other, name).flat[0] += np.float32(0.25)
        assert not genome_equal(g, other), name
    for name in ("enabled", "node_alive"):
        other = _copy(g)
        getattr(other, name).flat[-1] ^= True
        assert not genome_equal(g, other), name
    one_weight = _copy(g)
    one_weight.weights[0, 0] = np.nextafter(one_weight.weights[0, 0], np.float32(2.0))
    assert not genome_equal(g, one_weight)


def test_rows_round_trip_through_stack_and_device_arrays():
    a, b = _simple(seed=1), _simple(kind="snn", seed=2, n_alive=5)
    net, rates = stack_genomes([a, b])
    assert net.weights.shape == (2, 5 + O, 2 + 5) and rates.shape == (2, 4)
    assert genome_equal(genome_from_rows(net, rates, 0), a)
    assert genome_equal(genome_from_rows(net, rates, 1), b)
    as_jax = type(net)(
        **{f.name: jnp.asarray(getattr(net, f.name)) for f in dataclasses.fields(net)}
    )
    back = genome_from_rows(as_jax, jnp.asarray(rates), 1)
    assert genome_equal(back, b)
    back.weights[0, 0] = 7.0  # owns its memory
    assert net.weights[1, 0, 0] != 7.0


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_rates_at_the_floor_leave_the_network_unchanged(kind):
    floor = 2.0**-40  # exact in float32, so clamped rates equal the parent's
    config = XCSFConfig(net=kind, max_hidden=5, rate_min=floor)
    parent = _simple(kind=kind, rates=(floor,) * 4)
    rng = np.random.default_rng(3)
    for _ in range(200):
        child, rep = mutate(rng, parent, config, 2)
        assert not rep.network_changed
        assert rep.n_weights_mutated == rep.n_biases_mutated == rep.n_links_flipped == 0
        assert rep.construct == "none"
    # With the 3.2 draws forced below zero the rates stay clamped: the genome is identical.
    child, rep = mutate(_ForcedNormals([-1.0] * 4, 4), parent, config, 2)
    assert genome_equal(child, parent) and not rep.changed and not rep.network_changed


def test_mu_max_caps_mu_alone_and_at_most_that_share_of_weights_mutates():
    """The mu_max ablation: a 3.2 step that would take every rate to 1 leaves mu at the ceiling
    (0.1 rounded down to float32) and psi, omega, tau at SPEC 3.2's 1; a step below it is kept.
    Over many offspring of a mu = 1 parent about mu_max of its enabled weights mutate."""
    config = XCSFConfig(net="snn", max_hidden=4, mu_max=0.1)
    top = np.nextafter(np.float32(0.1), np.float32(0))  # float32(0.1) lies above 0.1
    assert float(top) < 0.1 < float(np.float32(0.1))
    parent = _simple(kind="snn", max_hidden=4, n_alive=2, rates=(1.0, 0.5, 0.5, 0.5), seed=2)
    child, _ = mutate(_ForcedNormals([10.0] * 4, 1), parent, config, 2)
    assert child.rates[0] == top and np.all(child.rates[1:] == 1.0)
    child, _ = mutate(_ForcedNormals([-3.0] * 4, 1), parent, config, 2)
    np.testing.assert_allclose(child.rates[0], np.exp(-3.0), rtol=1e-6)  # below it: kept
    lone = _simple(kind="snn", max_hidden=4, n_alive=2, rates=(1.0, 1e-3, 1e-3, 1e-3), seed=3)
    rng = np.random.default_rng(4)
    hits = [mutate(rng, lone, config, 2)[1].n_weights_mutated for _ in range(400)]
    share = np.sum(hits) / (400 * lone.enabled.sum())
    assert share < 0.1 + 0.02  # mu <= 0.1 for every offspring (mu=1 would mutate them all)


def test_mu_max_equal_to_rate_min_pins_mu_at_the_floor():
    """No float32 lies in [0.01, 0.01]: mu is pinned at 0.01 rounded up (the floor every rate
    keeps), whichever way the 3.2 step goes, and the other rates still reach 1."""
    config = XCSFConfig(net="mlp", max_hidden=4, rate_min=0.01, mu_max=0.01)
    floor = np.nextafter(np.float32(0.01), np.float32(1.0))
    parent = _simple(kind="mlp", max_hidden=4, n_alive=2, rates=(floor, 0.5, 0.5, 0.5), seed=2)
    up, _ = mutate(_ForcedNormals([10.0] * 4, 1), parent, config, 2)
    down, _ = mutate(_ForcedNormals([-10.0] * 4, 1), parent, config, 2)
    assert up.rates[0] == down.rates[0] == floor and float(floor) >= 0.01
    assert np.all(up.rates[1:] == 1.0) and np.all(down.rates[1:] == floor)


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_growth_at_max_hidden_is_refused_and_all_links_flip_at_tau_one(kind):
    config = XCSFConfig(net=kind, max_hidden=4)
    parent = _simple(kind=kind, max_hidden=4, n_alive=4, seed=5)
    # z > 0 clamps all rates at 1: psi = omega = 1 draws "add", tau = 1 flips every live link.
    child, rep = mutate(_ForcedNormals([10.0] * 4, 6), parent, config, 2)
    assert rep.construct == "add" and rep.growth_refused and rep.neuron == -1
    assert np.array_equal(child.node_alive, parent.node_alive)
    live = _live_mask(kind, 2, parent.node_alive)
    assert rep.n_links_flipped == live.sum()
    assert np.array_equal(child.enabled, live & ~parent.enabled)
    assert rep.n_weights_mutated == parent.enabled.sum()  # mu = 1
    _assert_valid(child, kind, 2, config)


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_removal_of_the_last_neuron_is_refused_and_others_are_cleared(kind):
    floor = 2.0**-30  # exact in float32
    config = XCSFConfig(net=kind, max_hidden=4, rate_min=floor)
    # psi = 1, omega = tau = mu = floor: a removal, and nothing else.
    z = [-30.0, 10.0, -30.0, -30.0]
    rates = (floor, 1.0, floor, floor)
    lone = _simple(kind=kind, max_hidden=4, n_alive=1, rates=rates)
    child, rep = mutate(_ForcedNormals(z, 7), lone, config, 2)
    assert rep.construct == "remove" and rep.removal_refused and rep.neuron == -1
    assert genome_equal(child, lone)
    full = _simple(kind=kind, max_hidden=4, n_alive=4, rates=rates)
    child, rep = mutate(_ForcedNormals(z, 8), full, config, 2)
    k = rep.neuron
    assert rep.construct == "remove" and not rep.removal_refused and full.node_alive[k]
    assert not child.node_alive[k]
    assert not child.enabled[k].any() and not child.enabled[:, 2 + k].any()
    assert child.node_sign[k] == 1.0 and child.bias[k] == 0.0
    # every other link is untouched
    keep = np.ones_like(full.enabled)
    keep[k, :] = keep[:, 2 + k] = False
    assert np.array_equal(child.weights[keep], full.weights[keep])
    assert np.array_equal(child.enabled[keep], full.enabled[keep])


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_per_network_connection_selection_flips_one_live_link_with_probability_tau(kind):
    config = XCSFConfig(net=kind, max_hidden=5, connection_selection="per_network")
    parent = _simple(kind=kind, max_hidden=5, n_alive=3, rates=(0.2, 0.3, 0.6, 0.25), seed=2)
    rng = np.random.default_rng(4)
    flips = expected = var = 0.0
    for _ in range(2000):
        child, rep = mutate(rng, parent, config, 2)
        assert rep.n_links_flipped in (0, 1)
        _assert_valid(child, kind, 2, config)
        if rep.construct != "none":  # an added or removed neuron changes links on its own
            continue
        changed = child.enabled != parent.enabled
        assert changed.sum() == rep.n_links_flipped
        assert not np.any(changed & ~_live_mask(kind, 2, parent.node_alive))
        tau = float(child.rates[3])  # the offspring's self-adapted tau (3.2 runs first)
        flips += rep.n_links_flipped
        expected += tau
        var += tau * (1 - tau)
    assert _within(flips, expected, var), (flips, expected)


def _within(count: float, mean: float, var: float) -> bool:
    return abs(count - mean) <= SD * math.sqrt(var) + 1e-9


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_event_frequencies_follow_the_offspring_rates(kind):
    """3.3-3.5: weights mutated ~ mu, events ~ psi, additions ~ omega, flips ~ tau."""
    config = XCSFConfig(net=kind, max_hidden=5)
    rng = np.random.default_rng(11)
    parents = [_simple(kind=kind, n_alive=n, rates=(0.2, 0.3, 0.6, 0.1), seed=n) for n in (1, 3, 5)]
    stats = {k: [0.0, 0.0, 0.0] for k in ("mu", "bias", "psi", "omega", "tau")}

    def add(key, hits, n, p):
        stats[key][0] += hits
        stats[key][1] += n * p
        stats[key][2] += n * p * (1 - p)

    for draw in range(3000):
        parent = parents[draw % 3]
        child, rep = mutate(rng, parent, config, 2)
        mu, psi, omega, tau = (float(r) for r in child.rates)
        add("mu", rep.n_weights_mutated, parent.enabled.sum(), mu)
        if kind == "mlp":
            add("bias", rep.n_biases_mutated, parent.node_alive.sum() + O, mu)
        add("psi", rep.construct != "none", 1, psi)
        if rep.construct != "none":
            add("omega", rep.construct == "add", 1, omega)
        add("tau", rep.n_links_flipped, _live_mask(kind, 2, child.node_alive).sum(), tau)
    for key, (hits, mean, var) in stats.items():
        if mean:
            assert _within(hits, mean, var), (key, hits, mean, var)


@pytest.mark.parametrize("kind", ["snn", "mlp"])
def test_new_neurons_links_types_and_weights(kind):
    """3.4: each legal link of a new neuron is enabled with p = new_link_p; SNN types 50/50."""
    floor = 2.0**-30
    config = XCSFConfig(net=kind, max_hidden=6, new_link_p=0.3, rate_min=floor)
    n_inputs = 3
    parent = _simple(kind=kind, n_inputs=n_inputs, max_hidden=6, n_alive=2, rates=(0.5,) * 4)
    # psi = omega = 1 and mu = tau = floor: every draw adds a neuron and nothing else happens.
    rng = _ForcedNormals([-30.0, 10.0, 10.0, -30.0], 12)
    links = cand = inhibitory = 0
    added = 4000
    for _ in range(added):
        child, rep = mutate(rng, parent, config, n_inputs)
        assert rep.construct == "add" and rep.n_links_flipped == 0 and rep.n_weights_mutated == 0
        k = rep.neuron
        assert k == 2  # the lowest free slot
        own = np.zeros_like(child.enabled)
        own[k, :] = own[:, n_inputs + k] = True
        own &= _live_mask(kind, n_inputs, child.node_alive)
        n_alive = int(child.node_alive.sum())
        # in: inputs (+ alive hidden incl. itself); out: outputs (+ the other alive hidden)
        assert own.sum() == (n_inputs + O + (2 * (n_alive - 1) + 1 if kind == "snn" else 0))
        links += child.enabled[own].sum()
        cand += own.sum()
        new_w = child.weights[own & child.enabled]
        assert np.all(new_w >= (0.0 if kind == "snn" else -1.0)) and np.all(new_w <= 1.0)
        inhibitory += child.node_sign[k] == -1.0
        if kind == "mlp":
            assert -1.0 <= child.bias[k] <= 1.0
    p = config.new_link_p
    assert _within(links, cand * p, cand * p * (1 - p))
    if kind == "snn":
        assert _within(inhibitory, added * 0.5, added * 0.25)
    else:
        assert inhibitory == 0


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_weight_steps_have_the_configured_size(distribution):
    """3.3 [A]: steps U(-s, s) or N(0, s), only on enabled weights."""
    s = 0.05
    floor = 2.0**-30
    config = XCSFConfig(
        net="snn", max_hidden=4, mutation_size=s, rate_min=floor, mutation_distribution=distribution
    )
    parent = _simple(max_hidden=4, n_alive=4, rates=(0.5, floor, floor, floor))
    parent.weights[parent.enabled] = 0.5  # far from the clamps at 0 and 1
    rng = np.random.default_rng(13)
    steps = []
    for _ in range(400):
        child, rep = mutate(rng, parent, config, 2)
        diff = child.weights.astype(np.float64) - parent.weights
        assert not diff[~parent.enabled].any()
        steps.append(diff[diff != 0])
    steps = np.concatenate(steps)
    sd = s / math.sqrt(3) if distribution == "uniform" else s
    if distribution == "uniform":
        assert np.all(np.abs(steps) <= s + 1e-7)
    assert abs(steps.mean()) <= SD * sd / math.sqrt(steps.size)
    assert abs(steps.std() / sd - 1.0) < 0.05


@pytest.mark.parametrize("distribution", ["uniform", "normal"])
def test_weight_steps_scale_with_the_offsprings_mu(distribution):
    """3.3 [A], mutation_scale="mu": the step's scale is the offspring's adapted mu ([XF])."""
    floor = 2.0**-30
    config = XCSFConfig(
        net="snn",
        max_hidden=4,
        rate_min=floor,
        mutation_distribution=distribution,
        mutation_scale="mu",
        mutation_size=0.5,  # ignored under mutation_scale="mu"
    )
    parent = _simple(max_hidden=4, n_alive=4, rates=(0.1, floor, floor, floor))
    parent.weights[parent.enabled] = 0.5  # the scales drawn stay far below the clamps
    rng = np.random.default_rng(15)
    z = []
    for _ in range(600):
        child, _ = mutate(rng, parent, config, 2)
        mu = float(child.rates[0])
        if mu > 0.12:  # keep clear of the clamps at 0 and 1 (0.5 +- 3 sd)
            continue
        diff = child.weights.astype(np.float64) - parent.weights
        steps = diff[diff != 0]
        if distribution == "uniform":
            assert np.all(np.abs(steps) <= mu * (1 + 1e-5) + 1e-7)
        z.append(steps / mu)
    z = np.concatenate(z)
    sd = 1 / math.sqrt(3) if distribution == "uniform" else 1.0
    assert z.size > 300
    assert abs(z.mean()) <= SD * sd / math.sqrt(z.size)
    assert abs(z.std() / sd - 1.0) < 0.08


def test_rates_self_adapt_log_normally():
    """3.2: log(rate'/rate) ~ N(0, 1), independently per rate, away from the clamps."""
    config = XCSFConfig(max_hidden=3, rate_min=2.0**-40)
    parent = _simple(max_hidden=3, n_alive=1, rates=(1e-4,) * 4)
    rng = np.random.default_rng(14)
    children = [mutate(rng, parent, config, 2)[0] for _ in range(4000)]
    z = np.log(np.array([c.rates for c in children], np.float64) / parent.rates)
    assert np.all(np.abs(z.mean(axis=0)) < SD / math.sqrt(len(z)))
    # the sd of a sample sd is about 1/sqrt(2n)
    assert abs(z.std() - 1.0) < SD / math.sqrt(2 * z.size)
    assert np.all(np.abs(z.std(axis=0) - 1.0) < SD / math.sqrt(2 * len(z)))
    assert np.all(np.abs(np.corrcoef(z.T) - np.eye(4)) < 0.08)


def test_same_seed_same_offspring():
    config = XCSFConfig(net="mlp", max_hidden=5)
    parent = _simple(kind="mlp", rates=(0.5, 0.9, 0.5, 0.5))
    a = mutate(np.random.default_rng(99), parent, config, 2)
    b = mutate(np.random.default_rng(99), parent, config, 2)
    assert genome_equal(a[0], b[0]) and a[1] == b[1]


def test_mutate_rejects_a_genome_of_the_wrong_shape():
    with pytest.raises(ValueError, match="weights"):
        mutate(np.random.default_rng(0), _simple(max_hidden=5), XCSFConfig(max_hidden=6), 2)
    with pytest.raises(ValueError, match="alive"):
        mutate(np.random.default_rng(0), _simple(n_alive=0), XCSFConfig(max_hidden=5), 2)


def test_roulette_frequencies_are_proportional_to_fitness():
    fitness = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    p = fitness / fitness.sum()
    rng = np.random.default_rng(15)
    picks = np.array([select_parents(rng, fitness) for _ in range(10000)])
    n = picks.size
    counts = np.bincount(picks.ravel(), minlength=5)
    assert counts[0] == 0
    for c, pk in zip(counts, p, strict=True):
        assert _within(c, n * pk, n * pk * (1 - pk))
    # two independent picks: P(i == j) = sum p^2
    same = float(np.sum(picks[:, 0] == picks[:, 1]))
    q = float(np.sum(p**2))
    assert _within(same, len(picks) * q, len(picks) * q * (1 - q))


def test_roulette_is_uniform_when_all_fitness_is_zero():
    rng = np.random.default_rng(16)
    picks = np.array([select_parents(rng, np.zeros(4)) for _ in range(5000)]).ravel()
    for c in np.bincount(picks, minlength=4):
        assert _within(c, picks.size / 4, picks.size * 0.25 * 0.75)
    with pytest.raises(ValueError):
        select_parents(rng, np.array([1.0, -0.5]))
    with pytest.raises(ValueError):
        select_parents(rng, np.array([]))


def test_offspring_params_by_hand():
    got = offspring_params(parent_error=3.0, parent_fitness=0.6, parent_num=3, parent_as=12.5, t=77)
    assert got == {
        "error": 3.0,
        "fitness": pytest.approx(0.02),
        "exp": 0.0,
        "num": 1,
        "as_size": 12.5,
        "ts": 77.0,
    }
    with pytest.raises(ValueError):
        offspring_params(1.0, 1.0, 0, 1.0, 0)


def test_should_run_ga_by_hand():
    ts, num = np.array([100.0, 160.0]), np.array([1, 3])
    # weighted mean ts = (100 + 3 * 160) / 4 = 145
    assert should_run_ga(200, ts, num, 50.0)  # 55 > 50
    assert not should_run_ga(195, ts, num, 50.0)  # 50 is not > 50
    assert should_run_ga(146, ts, num, 0.0)
    with pytest.raises(ValueError):
        should_run_ga(10, ts, np.zeros(2), 50.0)


def test_deletion_votes_by_hand():
    alive = np.array([True, True, True, False, True])
    num = np.array([2, 1, 1, 0, 1])
    fitness = np.array([0.6, 0.01, 0.001, 5.0, 0.001])
    as_size = np.array([10.0, 20.0, 5.0, 7.0, 3.0])
    exp = np.array([100.0, 100.0, 10.0, 100.0, 50.0])
    votes = deletion_votes(as_size, num, fitness, exp, alive, theta_del=50.0, delta=0.1)
    # F-bar = (0.6 + 0.01 + 0.001 + 0.001) / 5 = 0.1224, delta * F-bar = 0.01224.
    # 0: F/num = 0.3, no penalty -> 10 * 2.
    # 1: 0.01 < 0.01224 and exp 100 > 50 -> 20 * 0.1224 / 0.01.
    # 2: exp 10 -> 5.  3: dead -> 0.  4: exp 50 is not > 50 -> 3.
    np.testing.assert_allclose(votes, [20.0, 244.8, 5.0, 0.0, 3.0], rtol=1e-12)
    nobody = deletion_votes(as_size, num, fitness, exp, np.zeros(5, bool), 50.0, 0.1)
    assert np.array_equal(nobody, np.zeros(5))
    # Strict boundaries, exact in binary: F-bar = 2 / 4 = 0.5 and delta * F-bar = 0.25.
    # Slot 1 sits at F/num = 0.25 (not below), slot 2 at exp = 50 (not above); slot 3 is penalised:
    # 4 * 0.5 / 0.125.
    edge = deletion_votes(
        np.array([1.0, 2.0, 3.0, 4.0]),
        np.array([1, 1, 1, 1]),
        np.array([1.5, 0.25, 0.125, 0.125]),
        np.array([60.0, 60.0, 50.0, 60.0]),
        np.ones(4, bool),
        theta_del=50.0,
        delta=0.5,
    )
    np.testing.assert_allclose(edge, [1.0, 2.0, 3.0, 16.0], rtol=1e-12)
    zero_fit = deletion_votes(
        as_size, num, np.array([0.6, 0.0, 0.3, 0.0, 0.3]), exp, alive, 50.0, 0.1
    )
    assert np.all(np.isfinite(zero_fit)) and zero_fit[1] > votes[1]
