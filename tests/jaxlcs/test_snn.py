"""LIF kernels (jaxlcs.snn) against the plain-python reference and against hand-derived values."""

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from jaxlcs import snn
from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, Networks, live_links, random_networks
from tests.jaxlcs import reference

N_IN = 2
H = 6  # padded hidden layer of the parity tests (the kernels are shape-generic)
C = 40  # classifiers per drawn population
# The XLA kernel against the reference (tests/jaxlcs/test_native.py: the native one equals it).
CONFIG = XCSFConfig(net="snn", max_hidden=H, snn_kernel="xla")
PARAMS = snn.SNNParams.from_config(CONFIG)
LIF = reference.LIF(CONFIG.snn_a, CONFIG.snn_b, CONFIG.snn_c, CONFIG.snn_mthresh)
# A spike test this close to mthresh may go either way between float32 and float64; such
# classifiers are left out of the exact comparison (and their number is bounded below).
MARGIN = 1e-5

evaluate = jax.jit(snn.evaluate, static_argnames=("chunk", "unroll"))
rollout_all = jax.jit(jax.vmap(snn.rollout, in_axes=(0, None, 0, None)))


random_networks_jit = jax.jit(random_networks, static_argnums=(1, 2, 3, 4))


def draw_networks(
    seed: int,
    n: int = C,
    max_hidden: int = H,
    p_link: float = 0.7,
    p_inhibitory: float | None = None,
    weight_scale: float = 1.0,
    dirty: bool = False,
) -> Networks:
    """Random SNNs: `random_networks` with every hidden neuron alive and every legal link enabled
    (hidden->hidden and self-loops included, U[0,1] weights, 50/50 signs), then in numpy: a random
    subset of the hidden neurons kept alive (0 to max_hidden of them, not a prefix), each of their
    links kept with p_link, weights times weight_scale, and signs redrawn if p_inhibitory is given.
    `dirty` leaves the weights of disabled links and enables links of dead neurons, which the
    kernels must ignore."""
    cfg = CONFIG.replace(max_hidden=max_hidden)
    # Drawn C at a time (then cut to n) so that each padding compiles `random_networks` once.
    net = random_networks_jit(jax.random.PRNGKey(seed), max(n, C), cfg, N_IN, max_hidden)[0]
    net = jax.tree.map(lambda a: np.asarray(a)[:n], net)
    rng = np.random.default_rng(seed)
    n_alive = rng.integers(0, max_hidden + 1, n)
    alive = rng.random((n, max_hidden)).argsort(axis=1) < n_alive[:, None]
    live = live_links(net.enabled, alive, N_IN)
    enabled = live & (rng.random(live.shape) < p_link)
    weights = net.weights * weight_scale
    if dirty:
        enabled = enabled | (net.enabled & (rng.random(live.shape) < 0.3))
    else:
        weights = np.where(enabled, weights, 0.0)
    sign = net.node_sign
    if p_inhibitory is not None:
        sign = np.where(rng.random(alive.shape) < p_inhibitory, -1.0, 1.0)
    sign = np.where(alive, sign, 1.0)
    return Networks(
        weights=jnp.asarray(weights, jnp.float32),
        enabled=jnp.asarray(enabled),
        bias=jnp.asarray(net.bias),
        node_alive=jnp.asarray(alive),
        node_sign=jnp.asarray(sign, jnp.float32),
    )


def draw_state(seed: int, n: int = C, max_hidden: int = H) -> snn.SNNState:
    """A mid-trial state: membranes U[0, 1.2], some hidden spikes (whose membranes are c, eq. 3)."""
    rng = np.random.default_rng(seed + 1)
    m = rng.random((n, N_IN + max_hidden + N_OUTPUTS)) * 1.2
    spikes = rng.random((n, max_hidden)) < 0.4
    m[:, N_IN : N_IN + max_hidden] = np.where(spikes, CONFIG.snn_c, m[:, N_IN : N_IN + max_hidden])
    return snn.SNNState(jnp.asarray(m, jnp.float32), jnp.asarray(spikes))


def reference_rollouts(
    net: Networks, x, membrane, hidden_spikes, window: int, input_current: bool = False
):
    """The reference on every classifier of `net` from states membrane [C, I+H+O], spikes [C, H]."""
    net = jax.tree.map(np.asarray, net)
    return [
        reference.snn_rollout(
            net.weights[k],
            net.enabled[k],
            net.node_alive[k],
            net.node_sign[k],
            np.asarray(x),
            membrane[k],
            hidden_spikes[k],
            LIF,
            window,
            input_current,
        )
        for k in range(net.weights.shape[0])
    ]


def reference_from(net: Networks, x, state: snn.SNNState, window: int, input_current: bool = False):
    return reference_rollouts(
        net, x, np.asarray(state.membrane), np.asarray(state.hidden_spikes), window, input_current
    )


def assert_matches_reference(refs, counts, state: snn.SNNState, high=None, high_spikes=3):
    """Exact spikes, membranes to 1e-5, for every classifier not too close to the threshold;
    returns the mask of the classifiers compared."""
    counts, membrane, spikes = (
        np.asarray(a) for a in (counts, state.membrane, state.hidden_spikes)
    )
    clear = np.array([r.margin > MARGIN for r in refs])
    for k in np.flatnonzero(clear):
        r = refs[k]
        np.testing.assert_array_equal(counts[k], r.counts, err_msg=f"classifier {k} counts")
        np.testing.assert_array_equal(spikes[k], r.hidden_spikes, err_msg=f"classifier {k} spikes")
        np.testing.assert_allclose(membrane[k], r.membrane, atol=1e-5, err_msg=f"classifier {k}")
        if high is not None:
            expect = np.asarray(r.counts) >= high_spikes
            np.testing.assert_array_equal(np.asarray(high)[k], expect, err_msg=f"classifier {k}")
    return clear


def test_drawn_networks_exercise_every_link_kind():
    # The parity tests below mean something only if the draws hold what they claim.
    net = jax.tree.map(np.asarray, draw_networks(0))
    alive = net.node_alive
    rec = net.enabled[:, :H, N_IN:]
    assert (alive.sum(1) == 0).any() and (alive.sum(1) == H).any()
    assert (alive & (np.cumsum(alive, 1) < np.arange(1, H + 1))).any()  # not only prefixes
    assert np.einsum("chh->ch", rec).any()  # self-loops
    assert (rec & ~np.eye(H, dtype=bool)).any()  # hidden -> other hidden
    assert (net.node_sign[alive] < 0).any() and (net.node_sign[alive] > 0).any()
    assert not net.enabled[:, H:, :N_IN].any()  # no input -> output links (SPEC 2.3)


# --- the neuron model, by hand (SPEC 2.5) -----------------------------------------------------


def _lif_counts(current: float, steps: int = 5) -> int:
    spikes, m = 0, jnp.float32(CONFIG.snn_c_ini)
    for _ in range(steps):
        s, m = snn.lif(m, jnp.float32(current), PARAMS)
        spikes += int(s)
    return spikes


def test_lif_spike_counts_by_hand():
    # From m = c_ini = 0.5 with a = 0.3, b = 0.05, c = 0, mthresh = 1, m <- m + I + a - b*m:
    # I = 0:    0.775, 1.03625 -> spike, 0.3, 0.585, 0.85575          -> 1 spike (a/b = 6 > 1)
    # I = 0.22: 0.995, 1.46525 -> spike, 0.52, 1.014 -> spike, 0.52   -> 2 spikes
    # I = 0.23: 1.005 -> spike, 0.53, 1.0335 -> spike, 0.53, spike     -> 3 spikes
    # I = 0.25: 1.025 -> spike, 0.55, 1.0725 -> spike, 0.55, spike     -> 3 spikes
    # so a constant I needs > 0.225 (first sub-step over threshold) for 3 of 5: "I >~ 0.23".
    assert _lif_counts(0.0) == 1
    assert _lif_counts(0.22) == 2
    assert _lif_counts(0.23) == 3
    assert _lif_counts(0.25) == 3


@pytest.mark.parametrize(
    ("x", "trajectory"),
    [
        # The input neuron's membrane after sub-steps 1..5, hand-derived as above; 0 is a reset.
        (0.0, [0.775, 0.0, 0.3, 0.585, 0.85575]),  # one spike in the window
        (0.25, [0.0, 0.55, 0.0, 0.55, 0.0]),  # three spikes
    ],
)
def test_input_neuron_in_the_population_kernel(x, trajectory):
    # Five one-sub-step evaluations with the state carried are one five-sub-step window.
    net = draw_networks(0)
    state = snn.initial_state(C, N_IN, H, CONFIG.snn_c_ini)
    one_step = PARAMS.replace(window=1)
    for expected in trajectory:
        _, _, state = evaluate(net, jnp.array([x, x], jnp.float32), state, one_step, chunk=16)
        np.testing.assert_allclose(np.asarray(state.membrane[:, :N_IN]), expected, atol=1e-6)
    # One reset to c = 0 at I = 0, three at I = 0.25: the counts 1 and 3 of SPEC 2.5.
    assert sum(v == 0.0 for v in trajectory) == (1 if x == 0.0 else 3)


def test_fresh_input_neurons_quantise_the_input():
    # SPEC 2.4's input neuron from m = c_ini fires at sub-steps 1, 3, 5 for every constant
    # I in [0.225, 0.701) (the hand derivation above, with reset to c = 0: 0.55-0.95 after a
    # spike, over threshold one sub-step later), so no network can tell 0.3 from 0.6 in one fresh
    # evaluation. Under snn_input = "current" the hidden neurons get the values themselves.
    net = draw_networks(4, weight_scale=2.0)
    fresh = snn.initial_state(C, N_IN, H, CONFIG.snn_c_ini)
    low, high_x = jnp.array([0.3, 0.3], jnp.float32), jnp.array([0.6, 0.6], jnp.float32)
    for input_current in (False, True):
        params = PARAMS.replace(input_current=input_current)
        a = evaluate(net, low, fresh, params, chunk=16)[1]
        b = evaluate(net, high_x, fresh, params, chunk=16)[1]
        same = (np.asarray(a) == np.asarray(b)).all(axis=1)
        if input_current:
            assert not same.all()  # some networks now respond to the difference
        else:
            assert same.all()


def test_input_current_leaves_the_input_membranes():
    net = draw_networks(5)
    state = draw_state(5)
    params = PARAMS.replace(input_current=True)
    _, _, new = evaluate(net, jnp.array([0.9, 0.1], jnp.float32), state, params, chunk=16)
    np.testing.assert_array_equal(
        np.asarray(new.membrane[:, :N_IN]), np.asarray(state.membrane[:, :N_IN])
    )
    assert snn.SNNParams.from_config(CONFIG.replace(snn_input="current")).input_current
    assert not PARAMS.input_current


# --- parity with the reference ----------------------------------------------------------------


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    x=st.tuples(st.floats(0, 1, width=32), st.floats(0, 1, width=32)),
    p_link=st.sampled_from([0.2, 0.6, 1.0]),
    p_inhibitory=st.sampled_from([None, 0.0, 1.0]),
    weight_scale=st.sampled_from([0.3, 1.0, 3.0]),
    fresh=st.booleans(),
    window=st.sampled_from([1, 5]),
    input_current=st.booleans(),
)
def test_population_kernel_matches_reference(
    seed, x, p_link, p_inhibitory, weight_scale, fresh, window, input_current
):
    net = draw_networks(seed, p_link=p_link, p_inhibitory=p_inhibitory, weight_scale=weight_scale)
    state = snn.initial_state(C, N_IN, H, CONFIG.snn_c_ini) if fresh else draw_state(seed)
    x = jnp.asarray(x, jnp.float32)
    params = PARAMS.replace(window=window, input_current=input_current)
    high, counts, new = evaluate(net, x, state, params, chunk=16)
    refs = reference_from(net, x, state, window, input_current)
    # Inputs like 0.7 put a membrane at 1 - 1e-8 (0.7 + a from c = 0): float32 cannot settle those.
    assume(np.mean([r.margin > MARGIN for r in refs]) >= 0.9)
    assert_matches_reference(refs, counts, new, high, params.high_spikes)


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), input_current=st.booleans())
def test_per_classifier_rollout_matches_reference(seed, input_current):
    net = draw_networks(seed)
    state = draw_state(seed)
    x = jnp.asarray(np.random.default_rng(seed).random(N_IN), jnp.float32)
    params = PARAMS.replace(input_current=input_current)
    counts, new = rollout_all(net, x, state, params)
    refs = reference_from(net, x, state, PARAMS.window, input_current)
    assume(np.mean([r.margin > MARGIN for r in refs]) >= 0.9)
    assert_matches_reference(refs, counts, new)


@pytest.mark.parametrize("seed", [1, 2])
def test_chained_evaluations_carry_state(seed):
    # TCS carries membranes and last hidden spikes from one evaluation to the next (SPEC 2.7);
    # kernel and reference each carry their own.
    net = draw_networks(seed, weight_scale=2.0)
    rng = np.random.default_rng(seed)
    state = snn.initial_state(C, N_IN, H, CONFIG.snn_c_ini)
    ref_m, ref_s = np.asarray(state.membrane), np.asarray(state.hidden_spikes)
    compared = np.ones(C, bool)
    for _ in range(4):
        x = jnp.asarray(rng.random(N_IN), jnp.float32)
        _, counts, state = evaluate(net, x, state, PARAMS, chunk=16)
        refs = reference_rollouts(net, x, ref_m, ref_s, PARAMS.window)
        ref_m = [r.membrane for r in refs]
        ref_s = [r.hidden_spikes for r in refs]
        # A classifier once near the threshold may have diverged for good: drop it from then on.
        compared &= np.array([r.margin > MARGIN for r in refs])
        for k in np.flatnonzero(compared):
            np.testing.assert_array_equal(np.asarray(counts[k]), refs[k].counts)
            np.testing.assert_array_equal(np.asarray(state.hidden_spikes[k]), refs[k].hidden_spikes)
            np.testing.assert_allclose(np.asarray(state.membrane[k]), refs[k].membrane, atol=1e-5)
    assert compared.mean() >= 0.9


def test_dead_neurons_and_disabled_links_are_ignored():
    net = draw_networks(7, dirty=True)
    state = draw_state(7)
    x = jnp.array([0.4, 0.9], jnp.float32)
    high, counts, new = evaluate(net, x, state, PARAMS, chunk=16)
    refs = reference_from(net, x, state, PARAMS.window)
    assert assert_matches_reference(refs, counts, new, high).mean() >= 0.9
    # Dead neurons keep their membranes and never spike.
    dead = ~np.asarray(net.node_alive)
    hidden_m = slice(N_IN, N_IN + H)
    np.testing.assert_array_equal(
        np.asarray(new.membrane[:, hidden_m])[dead], np.asarray(state.membrane[:, hidden_m])[dead]
    )
    assert not np.asarray(new.hidden_spikes)[dead].any()


@pytest.mark.parametrize(("n", "chunk", "max_hidden"), [(1, 32, H), (33, 16, 16)])
def test_population_size_need_not_divide_the_block(n, chunk, max_hidden):
    # A block larger than C, and (at the production padding H = 16) a last block that overlaps.
    net = draw_networks(3, n=n, max_hidden=max_hidden)
    state = draw_state(3, n=n, max_hidden=max_hidden)
    x = jnp.array([0.65, 0.15], jnp.float32)
    high, counts, new = evaluate(net, x, state, PARAMS, chunk=chunk)
    refs = reference_from(net, x, state, PARAMS.window)
    assert assert_matches_reference(refs, counts, new, high).mean() >= 0.9


# --- jit, vmap over seeds, no recompilation ---------------------------------------------------


def test_vmap_over_seeds_equals_each_seed_alone():
    n_seeds = 3
    nets = [draw_networks(10 + s) for s in range(n_seeds)]
    states = [draw_state(10 + s) for s in range(n_seeds)]
    xs = jnp.asarray(np.random.default_rng(0).random((n_seeds, N_IN)), jnp.float32)
    stack = partial(jax.tree.map, lambda *a: jnp.stack(a))
    batched = jax.jit(jax.vmap(partial(snn.evaluate, chunk=16), in_axes=(0, 0, 0, None)))
    high_b, counts_b, state_b = batched(stack(*nets), xs, stack(*states), PARAMS)
    for s in range(n_seeds):
        high, counts, state = evaluate(nets[s], xs[s], states[s], PARAMS, chunk=16)
        np.testing.assert_array_equal(np.asarray(high_b[s]), np.asarray(high))
        np.testing.assert_array_equal(np.asarray(counts_b[s]), np.asarray(counts))
        np.testing.assert_array_equal(np.asarray(state_b.membrane[s]), np.asarray(state.membrane))
        np.testing.assert_array_equal(
            np.asarray(state_b.hidden_spikes[s]), np.asarray(state.hidden_spikes)
        )


def test_new_values_do_not_recompile():
    def run(net, x, state, params):
        return snn.evaluate(net, x, state, params, chunk=16)

    f = jax.jit(run)  # a fresh function: its own compilation cache
    f(draw_networks(20), jnp.array([0.1, 0.2]), draw_state(20), PARAMS)
    other = PARAMS.replace(a=jnp.float32(0.25), mthresh=jnp.float32(0.9))
    f(draw_networks(21), jnp.array([0.8, 0.3]), draw_state(21), other)
    assert f._cache_size() == 1
