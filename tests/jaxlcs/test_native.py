"""The native LIF kernel (jaxlcs.native) against the XLA kernel (snn._evaluate_population), which
tests/jaxlcs/test_snn.py checks against the plain-Python reference: equal results, bit for bit,
for every shape the kernel compiles specially and for the generic code, both input modes, fresh
and mid-trial states, chained evaluations, per-classifier inputs, populations that are not a
multiple of the 8 lanes, several threads, and vmap over seeds.

The native tests skip only where the kernel legitimately cannot be built (no C++ compiler, or
a CPU without AVX2 and FMA); anywhere else a build failure fails them.
"""

import os
import shutil
import warnings
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxlcs import native, snn, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import Networks, empty, live_links, random_networks
from tests.jaxlcs import reference


def _can_build() -> str | None:
    """Why the native kernel cannot be built here, or None if it should build."""
    if shutil.which(os.environ.get("CXX", "c++")) is None:
        return "no C++ compiler"
    try:
        flags = Path("/proc/cpuinfo").read_text()
    except OSError:
        return "no /proc/cpuinfo"
    if " avx2" not in flags or " fma" not in flags:
        return "CPU without AVX2 and FMA"
    if jax.default_backend() != "cpu":
        return "backend is not the CPU"
    return None


WHY_NOT = _can_build()
needs_native = pytest.mark.skipif(WHY_NOT is not None, reason=f"native kernel: {WHY_NOT}")

evaluate = jax.jit(snn.evaluate)


@pytest.fixture(autouse=True)
def _optimised_xla():
    """The XLA side compiled as users run it: the native kernel reproduces the optimised kernel's
    arithmetic, and the suite otherwise compiles with most optimisations off (tests/conftest.py).
    The flag is read at compilation and is not part of a jitted function's cache key, so these
    tests compile through their own `evaluate`, used nowhere else."""
    before = jax.config.read("jax_disable_most_optimizations")
    jax.config.update("jax_disable_most_optimizations", False)
    yield
    jax.config.update("jax_disable_most_optimizations", before)


def draw(seed: int, n: int, n_in: int, max_hidden: int, dirty: bool, mid_trial: bool):
    """A population of random SNNs (a random subset of hidden neurons alive, links enabled with
    p = 0.6, 30% inhibitory, weights scaled by 0.5-4) and a state: fresh, or mid-trial (random
    membranes and hidden spikes). `dirty` also enables some links of dead neurons and keeps
    weights on disabled links, which the kernels must ignore."""
    cfg = XCSFConfig(net="snn", max_hidden=max_hidden)
    net = jax.tree.map(np.asarray, random_networks(jax.random.PRNGKey(seed), n, cfg, n_in)[0])
    rng = np.random.default_rng(seed)
    alive = rng.random((n, max_hidden)) < rng.random((n, 1))
    enabled = np.asarray(live_links(net.enabled, alive, n_in)) & (
        rng.random(net.enabled.shape) < 0.6
    )
    weights = net.weights * [0.5, 1.0, 2.0, 4.0][seed % 4]
    if dirty:
        enabled |= rng.random(enabled.shape) < 0.05
    else:
        weights = np.where(enabled, weights, 0.0)
    sign = np.where(rng.random((n, max_hidden)) < 0.3, -1.0, 1.0)
    net = Networks(
        jnp.asarray(weights, jnp.float32),
        jnp.asarray(enabled),
        jnp.asarray(net.bias),
        jnp.asarray(alive),
        jnp.asarray(sign, jnp.float32),
    )
    state = snn.initial_state(n, n_in, max_hidden, cfg.snn_c_ini)
    if mid_trial:
        m = rng.random(state.membrane.shape).astype(np.float32) * 1.2
        spikes = rng.random((n, max_hidden)) < 0.4
        hidden = slice(n_in, n_in + max_hidden)
        m[:, hidden] = np.where(spikes, cfg.snn_c, m[:, hidden])
        state = snn.SNNState(jnp.asarray(m), jnp.asarray(spikes))
    return net, state, snn.SNNParams.from_config(cfg.replace(snn_kernel="xla"))


def assert_equal(a, b):
    for u, v in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))


@needs_native
@pytest.mark.parametrize(
    ("n_in", "max_hidden"),
    [(2, 16), (2, 8), (6, 16), (6, 8), (1, 4), (3, 6), (2, 24)],  # compiled shapes, then generic
)
@pytest.mark.parametrize("input_current", [False, True])
def test_native_equals_xla_bit_for_bit(n_in, max_hidden, input_current):
    for seed in range(4):
        n = 203  # not a multiple of the 8 lanes
        net, state, params = draw(seed, n, n_in, max_hidden, seed % 2 == 0, seed % 3 != 0)
        rng = np.random.default_rng(seed)
        shape = (n, n_in) if seed % 2 else (n_in,)  # per-classifier inputs (TCS) or one shared
        x = jnp.asarray(rng.random(shape), jnp.float32)
        px = params.replace(input_current=input_current)
        pn = px.replace(native=True, threads=1)
        sx = sn = state
        for _ in range(3):  # chained: each carries its own state (TCS, SPEC 2.7)
            out_x, out_n = evaluate(net, x, sx, px), evaluate(net, x, sn, pn)
            assert_equal(out_x, out_n)
            sx, sn = out_x[2], out_n[2]
        assert np.asarray(out_x[1]).any()  # some outputs spiked: the comparison has content


@needs_native
@pytest.mark.parametrize("window", [1, 3, 5])
def test_native_equals_xla_for_other_windows(window):
    net, state, params = draw(11, 64, 2, 16, False, True)
    x = jnp.array([0.35, 0.9], jnp.float32)
    px = params.replace(window=window, high_spikes=1)
    assert_equal(evaluate(net, x, state, px), evaluate(net, x, state, px.replace(native=True)))


@needs_native
@pytest.mark.parametrize("threads", [0, 1, 2, 3])
def test_threads_do_not_change_the_result(threads):
    # 2500 classifiers: 3 chunks of 1024, so 0 (XLA's pool) and 2-3 threads split the population.
    net, state, params = draw(5, 2500, 2, 16, True, True)
    x = jnp.array([0.6, 0.2], jnp.float32)
    want = evaluate(net, x, state, params)
    assert_equal(want, evaluate(net, x, state, params.replace(native=True, threads=threads)))


@needs_native
def test_native_under_vmap_over_seeds():
    draws = [draw(20 + s, 120, 2, 16, False, s == 1) for s in range(3)]
    stack = partial(jax.tree.map, lambda *a: jnp.stack(a))
    nets, states = stack(*[d[0] for d in draws]), stack(*[d[1] for d in draws])
    params = draws[0][2]
    xs = jnp.asarray(np.random.default_rng(0).random((3, 2)), jnp.float32)
    batched = jax.jit(jax.vmap(snn.evaluate, in_axes=(0, 0, 0, None)))
    got = batched(nets, xs, states, params.replace(native=True))
    assert_equal(got, batched(nets, xs, states, params))
    for s in range(3):  # and each seed alone
        alone = evaluate(draws[s][0], xs[s], draws[s][1], params.replace(native=True))
        assert_equal(jax.tree.map(lambda a, s=s: a[s], got), alone)


@needs_native
def test_native_matches_the_reference():
    # The plain-Python reference from the paper's equations (as test_snn does for XLA's kernel).
    net, state, params = draw(3, 40, 2, 6, True, True)
    cfg = XCSFConfig(net="snn", max_hidden=6)
    lif = reference.LIF(cfg.snn_a, cfg.snn_b, cfg.snn_c, cfg.snn_mthresh)
    x = np.array([0.45, 0.8], np.float32)
    _, counts, new = evaluate(net, jnp.asarray(x), state, params.replace(native=True))
    host = jax.tree.map(np.asarray, (net, state))
    (n, st) = host
    compared = 0
    for k in range(40):
        r = reference.snn_rollout(
            n.weights[k],
            n.enabled[k],
            n.node_alive[k],
            n.node_sign[k],
            x,
            st.membrane[k],
            st.hidden_spikes[k],
            lif,
            5,
            False,
        )
        if r.margin <= 1e-5:  # too close to the threshold for float32 against float64
            continue
        compared += 1
        np.testing.assert_array_equal(np.asarray(counts[k]), r.counts)
        np.testing.assert_array_equal(np.asarray(new.hidden_spikes[k]), r.hidden_spikes)
        np.testing.assert_allclose(np.asarray(new.membrane[k]), r.membrane, atol=1e-5)
    assert compared >= 36


@needs_native
def test_config_picks_the_kernel():
    assert snn.SNNParams.from_config(XCSFConfig(snn_kernel="native")).native
    assert snn.SNNParams.from_config(XCSFConfig(snn_kernel="auto")).native
    assert not snn.SNNParams.from_config(XCSFConfig(snn_kernel="xla")).native
    assert snn.SNNParams.from_config(XCSFConfig(snn_kernel_threads=2)).threads == 2


def test_bad_kernel_choice_raises_value_error():
    with pytest.raises(ValueError, match="snn_kernel"):
        native.use_native("cuda")
    with pytest.raises(ValueError, match="update_kernel"):
        native.use_native("cuda", "update_kernel")
    with pytest.raises(ValueError, match="update_kernel"):
        XCSFConfig(update_kernel="gpu")


# ---------------------------------------------------------------------------------------------
# The set update (sets.cc) against XLA's elementwise `update_set`


def _set_case(seed: int, c: int, n_in: int, frac: float):
    """A population of c rows with varied learning state (young and experienced, errors below
    and above eps0, numerosities 1-5, some rows dead), a set of about frac of the live rows, a
    state x and a payoff."""
    cfg = XCSFConfig(net="mlp", N=c)
    rng = np.random.default_rng(seed)
    pop = empty(cfg, n_in, 4)
    c = pop.capacity
    alive = rng.random(c) < 0.9
    pop = pop.replace(
        exp=jnp.asarray(rng.integers(0, 30, c), jnp.float32),
        error=jnp.asarray(rng.exponential(20.0, c) * (rng.random(c) < 0.8), jnp.float32),
        pred_w=jnp.asarray(rng.normal(0, 300, (c, n_in + 1)), jnp.float32),
        as_size=jnp.asarray(rng.exponential(100.0, c), jnp.float32),
        fitness=jnp.asarray(rng.random(c), jnp.float32),
        num=jnp.asarray(np.where(alive, rng.integers(1, 6, c), 0), jnp.int32),
        alive=jnp.asarray(alive),
    )
    in_set = jnp.asarray(alive & (rng.random(c) < frac))
    x = jnp.asarray(rng.random(n_in), jnp.float32)
    payoff = jnp.float32(rng.choice([0.0, 1000.0, rng.normal(600, 300)]))
    return cfg, pop, in_set, x, payoff


_SET_FIELDS = ("exp", "pred_w", "error", "as_size", "fitness")


def _set_update(kernel):
    """A jitted `update_set` of one kernel, returning the fields it changes (its own function,
    compiled under the optimised-XLA fixture)."""

    def f(pop, in_set, x, payoff, cfg):
        new = xcsf.update_set(pop, in_set, x, payoff, cfg.replace(update_kernel=kernel))
        return tuple(getattr(new, n) for n in _SET_FIELDS)

    return jax.jit(f, static_argnums=4)


@needs_native
@pytest.mark.parametrize("n_in", [2, 6])
@pytest.mark.parametrize("frac", [0.0, 0.01, 0.3, 1.0])
@pytest.mark.parametrize("order", ["after_prediction", "before_prediction"])
def test_native_set_update_equals_xla_bit_for_bit(n_in, frac, order):
    xla_f, native_f = _set_update("xla"), _set_update("native")
    for seed in range(3):
        cfg, pop, in_set, x, payoff = _set_case(seed, 997, n_in, frac)
        cfg = cfg.replace(error_order=order)
        want, got = xla_f(pop, in_set, x, payoff, cfg), native_f(pop, in_set, x, payoff, cfg)
        for name, a, b in zip(_SET_FIELDS, want, got, strict=True):
            assert np.asarray(a).tobytes() == np.asarray(b).tobytes(), (name, seed)
        if frac > 0:  # the comparison has content: the set's rows changed
            assert not np.array_equal(np.asarray(want[1]), np.asarray(pop.pred_w))


@needs_native
def test_native_set_update_under_vmap_over_seeds():
    cases = [_set_case(30 + s, 500, 2, 0.2) for s in range(3)]
    cfg = cases[0][0]
    stack = partial(jax.tree.map, lambda *a: jnp.stack(a))
    pops, sets = stack(*[c[1] for c in cases]), jnp.stack([c[2] for c in cases])
    xs, payoffs = jnp.stack([c[3] for c in cases]), jnp.stack([c[4] for c in cases])

    def batched(kernel):
        f = _set_update(kernel)
        return jax.jit(jax.vmap(lambda p, s, x, r: f(p, s, x, r, cfg)))(pops, sets, xs, payoffs)

    want, got = batched("xla"), batched("native")
    assert_equal(want, got)
    alone = _set_update("native")
    for s, (_, pop, in_set, x, payoff) in enumerate(cases):
        assert_equal(jax.tree.map(lambda a, s=s: a[s], got), alone(pop, in_set, x, payoff, cfg))


def test_a_failed_build_says_why(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXLCS_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CXX", "no-such-compiler-jaxlcs")
    with pytest.raises(native.NativeUnavailable, match="no C\\+\\+ compiler"):
        native.build()
    fake = tmp_path / "fake-cxx"
    fake.write_text("#!/bin/sh\necho 'broken compiler' >&2\nexit 1\n")
    fake.chmod(0o755)
    monkeypatch.setenv("CXX", str(fake))
    with pytest.raises(native.NativeUnavailable, match="broken compiler"):
        native.build()
    assert not list(tmp_path.glob("*.so"))  # nothing half-built left in the cache


def test_auto_falls_back_to_xla_with_a_warning(monkeypatch):
    def unavailable():
        raise native.NativeUnavailable("test: no kernel")

    monkeypatch.setattr(native, "ensure", unavailable)
    native._auto.cache_clear()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert native.use_native("auto") is False
        assert any("XLA kernels are used" in str(w.message) for w in caught)
        with pytest.raises(native.NativeUnavailable, match="test: no kernel"):
            native.use_native("native")
    finally:
        native._auto.cache_clear()


@needs_native
def test_the_library_is_built_once_into_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("JAXLCS_CACHE_DIR", str(tmp_path))
    path = native.build()
    assert path.parent == tmp_path and path.exists()
    stamp = path.stat().st_mtime_ns
    assert native.build() == path and path.stat().st_mtime_ns == stamp  # reused, not rebuilt
