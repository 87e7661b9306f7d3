"""Padded fixed-capacity classifier tensors (device side) and their network layout.

Every classifier's condition/action is one network with `I` inputs, up to `H = max_hidden` hidden
neurons and `O = 3` outputs (out1, out2, don't-match; SPEC 2.1). Links are stored in one matrix per
classifier indexed ``[target, source]``:

- targets: the H hidden neurons, then the O outputs  -> ``H + O`` rows
- sources: the I inputs, then the H hidden neurons     -> ``I + H`` columns

so ``weights[c, t, s]`` is the weight of the link s -> t. Which links are legal depends on the kind
(`legal_links`): MLP has input->hidden and hidden->output (SPEC 2.2); the SNN adds hidden->hidden,
self-loops included (the recurrent links, SPEC 2.3). A link of a dead hidden neuron is never
enabled. Disabled links hold weight 0 and dead neurons sign +1 and bias 0, so two classifiers with
the same network compare equal element by element (SPEC 1.15).

A population of capacity C (N plus room for what covering and the GA insert before deletion) is a
`Population` pytree; with S seeds run together every leaf has a leading seed axis.
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from jaxlcs import patterns
from jaxlcs.config import XCSFConfig
from jaxlcs.numerics import float32_at_least, float32_at_most, tree_sum

N_OUTPUTS = 3
DONT_MATCH = 2  # index of the don't-match output neuron (SPEC 1.2)
N_RATES = 4  # mu, psi, omega, tau (SPEC 3.2)
MU, PSI, OMEGA, TAU = range(N_RATES)


@functools.cache
def rate_bounds(rate_min: float, mu_max: float) -> tuple[np.ndarray, np.ndarray]:
    """The clamp of each rate (mu, psi, omega, tau) as two read-only float32 [4] arrays (lo, hi):
    lo is rate_min rounded up to float32 and hi is 1, with mu's lowered to mu_max rounded down, so
    a stored float32 rate lies in [rate_min, 1] and mu in [rate_min, mu_max] (SPEC 3.2;
    `XCSFConfig.mu_max`). When no float32 lies between rate_min and mu_max (mu_max == rate_min
    = 0.0005, say), mu is pinned at lo, which exceeds mu_max by less than one float32 step."""
    lo = np.full(N_RATES, float32_at_least(rate_min), np.float32)
    hi = np.ones(N_RATES, np.float32)
    hi[MU] = max(float32_at_most(mu_max), float(lo[MU]))
    for a in (lo, hi):
        a.flags.writeable = False
    return lo, hi


@struct.dataclass
class Networks:
    """The genome's network part. Shapes for C classifiers (no seed axis):

    weights:    [C, H+O, I+H] float32, link s -> t at [t, s]
    enabled:    [C, H+O, I+H] bool
    bias:       [C, H+O] float32 (MLP hidden and output biases, SPEC 2.2 [A]; 0 for the SNN)
    node_alive: [C, H] bool
    node_sign:  [C, H] float32, +1 excitatory / -1 inhibitory (SNN hidden neurons; +1 for MLP)
    """

    weights: jax.Array
    enabled: jax.Array
    bias: jax.Array
    node_alive: jax.Array
    node_sign: jax.Array


@struct.dataclass
class Population:
    """Padded classifier population. Shapes for capacity C (no seed axis):

    net:      Networks
    rates:    [C, 4] float32 self-adaptive (mu, psi, omega, tau) in [rate_min, 1]
    pred_w:   [C, I+1] float32 NLMS prediction weights, index 0 on x0 (SPEC 1.4)
    error, fitness, exp, ts, as_size: [C] float32
    num:      [C] int32 numerosity (0 for empty slots)
    alive:    [C] bool
    whash:    [C] uint32 `weights_hash(net.weights)`, kept with the networks: `replace(net=...)`
              recomputes it unless given `whash` too; the kernels that write a few networks
              update it for those (`xcsf.write_row`). `xcsf.identical` reads it to find an
              offspring's possible twins without reading every weight (SPEC 1.15).
    cache:    dict of [C, ...] arrays or None, what the step evaluates the networks from where
              the config has `eval_cache` (`cache_shapes`): an SNN's pattern tables ("table"
              [C, P] uint8, `jaxlcs.patterns`) or an MLP's enabled weights ("w_hid" [C, H, I],
              "w_out" [C, O, H]). Derived from the networks and kept with them like `whash`:
              `replace(net=...)` without `cache` drops it (None: the step evaluates every genome),
              `xcsf.with_cache` rebuilds it, the kernels that write a few networks write theirs.
    """

    net: Networks
    rates: jax.Array
    pred_w: jax.Array
    error: jax.Array
    fitness: jax.Array
    exp: jax.Array
    ts: jax.Array
    as_size: jax.Array
    num: jax.Array
    alive: jax.Array
    whash: jax.Array
    cache: dict | None = None

    @property
    def capacity(self) -> int:
        return self.alive.shape[-1]


def _replace_keeping_hash(self: Population, **updates) -> Population:
    """`Population.replace`: new networks without `whash` get their hashes recomputed, so
    that no caller can leave them stale (a stale hash would hide a twin: SPEC 1.15)."""
    if isinstance(updates.get("net"), Networks) and "whash" not in updates:
        updates["whash"] = weights_hash(updates["net"].weights)
    if isinstance(updates.get("net"), Networks) and "cache" not in updates:
        updates["cache"] = None  # stale: `xcsf.with_cache` rebuilds it
    return dataclasses.replace(self, **updates)


Population.replace = _replace_keeping_hash  # after struct.dataclass, which sets its own


def weights_hash(weights: jax.Array) -> jax.Array:
    """[..., H+O, I+H] float32 -> [...] uint32, equal for networks whose weights are equal under
    ==: the bit patterns (with -0 and anything == 0 as +0) times per-position odd constants,
    summed modulo 2^32. Integer sums are exact in any order, so equal weights hash alike however
    XLA sums. jax in, jax out; numpy in, numpy out."""
    xp = jnp if isinstance(weights, jax.Array) else np
    w = xp.where(weights == 0.0, xp.float32(0.0), weights).astype(xp.float32)
    w = w.reshape(w.shape[:-2] + (-1,))
    if xp is jnp:
        bits = jax.lax.bitcast_convert_type(w, jnp.uint32)
    else:
        bits = w.view(np.uint32)
    mult = (2 * xp.arange(bits.shape[-1], dtype=xp.uint32) + 1) * xp.uint32(0x9E3779B1)
    return xp.sum(bits * mult, axis=-1, dtype=xp.uint32)


def capacity_for(config: XCSFConfig, n_actions: int) -> int:
    """Slots needed: N macroclassifiers at most, plus what one covering pass (one per action) or
    one GA event (two offspring) inserts before deletion brings sum(num) back to N
    (SPEC 1.3, 1.16)."""
    return config.N + max(n_actions, 2)


def legal_links(kind: str, n_inputs: int, max_hidden: int) -> np.ndarray:
    """Static legal-link mask [H+O, I+H] for a network kind (SPEC 2.2, 2.3; no input->output)."""
    if kind not in ("snn", "mlp"):
        raise ValueError(f"kind must be 'snn' or 'mlp', got {kind!r}")
    h = max_hidden
    legal = np.zeros((h + N_OUTPUTS, n_inputs + h), dtype=bool)
    legal[:h, :n_inputs] = True  # input -> hidden
    legal[h:, n_inputs:] = True  # hidden -> output
    if kind == "snn":
        legal[:h, n_inputs:] = True  # hidden -> hidden, self-loops included
    return legal


def live_links(legal, node_alive, n_inputs: int):
    """Legal links whose hidden endpoints are alive: [..., H+O, I+H] from node_alive [..., H].

    numpy in, numpy out (the host GA calls it per offspring); jax in, jax out (device side).
    """
    xp = jnp if isinstance(node_alive, jax.Array) else np
    lead = node_alive.shape[:-1]
    ones_in = xp.ones(lead + (n_inputs,), bool)
    ones_out = xp.ones(lead + (N_OUTPUTS,), bool)
    target_ok = xp.concatenate([node_alive, ones_out], axis=-1)
    source_ok = xp.concatenate([ones_in, node_alive], axis=-1)
    return legal & target_ok[..., :, None] & source_ok[..., None, :]


def cache_shapes(config: XCSFConfig, n_inputs: int) -> dict | None:
    """The evaluation cache of one classifier, {name: (shape, dtype)}, or None where the config
    has none (`Population.cache`): the SNN's pattern tables where they apply (fresh membranes,
    `jaxlcs.patterns`), the MLP's enabled input->hidden and hidden->output weights."""
    if not config.eval_cache:
        return None
    if config.net == "mlp":
        h = config.max_hidden
        return {"w_hid": ((h, n_inputs), jnp.float32), "w_out": ((N_OUTPUTS, h), jnp.float32)}
    ps = patterns.for_config(config, n_inputs)
    return None if ps is None else {"table": ((ps.n_patterns,), jnp.uint8)}


def empty(config: XCSFConfig, n_inputs: int, n_actions: int) -> Population:
    """An all-empty population of capacity `capacity_for(config, n_actions)` (device side), with
    an all-zero evaluation cache where the config has one (`cache_shapes`)."""
    c = capacity_for(config, n_actions)
    h = config.max_hidden
    t, s = h + N_OUTPUTS, n_inputs + h
    f32 = jnp.float32
    shapes = cache_shapes(config, n_inputs)
    net = Networks(
        weights=jnp.zeros((c, t, s), f32),
        enabled=jnp.zeros((c, t, s), bool),
        bias=jnp.zeros((c, t), f32),
        node_alive=jnp.zeros((c, h), bool),
        node_sign=jnp.ones((c, h), f32),
    )
    return Population(
        net=net,
        rates=jnp.zeros((c, N_RATES), f32),
        pred_w=jnp.zeros((c, n_inputs + 1), f32),
        error=jnp.zeros((c,), f32),
        fitness=jnp.zeros((c,), f32),
        exp=jnp.zeros((c,), f32),
        ts=jnp.zeros((c,), f32),
        as_size=jnp.zeros((c,), f32),
        num=jnp.zeros((c,), jnp.int32),
        alive=jnp.zeros((c,), bool),
        whash=weights_hash(net.weights),
        cache=None
        if shapes is None
        else {k: jnp.zeros((c,) + shape, dtype) for k, (shape, dtype) in shapes.items()},
    )


def random_networks(
    key: jax.Array, n: int, config: XCSFConfig, n_inputs: int, n_hidden: int | None = None
) -> tuple[Networks, jax.Array]:
    """`n` random networks as made at birth or by covering (SPEC 2.8), with their rates.

    Device side, jittable with `n`, `config` and `n_inputs` static. Returns (Networks with leading
    axis n, rates [n, 4]).
    """
    h = config.max_hidden
    h0 = config.initial_hidden if n_hidden is None else n_hidden
    k_sign, k_link, k_w, k_b, k_rate = jax.random.split(key, 5)
    node_alive = jnp.broadcast_to(jnp.arange(h) < h0, (n, h))
    if config.net == "snn":
        sign = jnp.where(jax.random.bernoulli(k_sign, 0.5, (n, h)), 1.0, -1.0)
        sign = jnp.where(node_alive, sign, 1.0).astype(jnp.float32)
        lo = 0.0
    else:
        sign = jnp.ones((n, h), jnp.float32)
        lo = -1.0
    legal = jnp.asarray(legal_links(config.net, n_inputs, h))
    live = live_links(legal, node_alive, n_inputs)
    enabled = live & jax.random.bernoulli(k_link, config.birth_link_p, live.shape)
    weights = jnp.where(enabled, jax.random.uniform(k_w, live.shape, minval=lo, maxval=1.0), 0.0)
    if config.net == "mlp":
        bias_alive = jnp.concatenate([node_alive, jnp.ones((n, N_OUTPUTS), bool)], axis=-1)
        bias = jax.random.uniform(k_b, (n, h + N_OUTPUTS), minval=-1.0, maxval=1.0)
        bias = jnp.where(bias_alive, bias, 0.0)
    else:
        bias = jnp.zeros((n, h + N_OUTPUTS), jnp.float32)
    # U(0, max]: 1 - U[0,1) lies in (0, 1].
    u = 1.0 - jax.random.uniform(k_rate, (n, N_RATES))
    lo, hi = rate_bounds(config.rate_min, config.mu_max)
    rates = jnp.clip(u * jnp.asarray(config.rate_init_max, jnp.float32), lo, hi)
    net = Networks(
        weights=weights.astype(jnp.float32),
        enabled=enabled,
        bias=bias.astype(jnp.float32),
        node_alive=node_alive,
        node_sign=sign,
    )
    return net, rates.astype(jnp.float32)


def connected_hidden(enabled: jax.Array, node_alive: jax.Array, n_inputs: int) -> jax.Array:
    """Connected hidden neurons [..., H] (SPEC 2.9 [A]): alive, with at least one enabled incoming
    and one enabled outgoing link, self-loops not counted."""
    h = node_alive.shape[-1]
    eye = jnp.eye(h, dtype=bool)
    hidden_in = enabled[..., :h, :]  # rows: hidden targets
    self_in = jnp.concatenate(
        [
            jnp.zeros(node_alive.shape[:-1] + (h, n_inputs), bool),
            jnp.broadcast_to(eye, hidden_in.shape[:-2] + (h, h)),
        ],
        axis=-1,
    )
    has_in = jnp.any(hidden_in & ~self_in, axis=-1)
    hidden_out = enabled[..., :, n_inputs:]  # columns: hidden sources
    self_out = jnp.concatenate(
        [
            jnp.broadcast_to(eye, hidden_out.shape[:-2] + (h, h)),
            jnp.zeros(node_alive.shape[:-1] + (N_OUTPUTS, h), bool),
        ],
        axis=-2,
    )
    has_out = jnp.any(hidden_out & ~self_out, axis=-2)
    return node_alive & has_in & has_out


def population_stats(pop: Population, kind: str, n_inputs: int) -> dict[str, jax.Array]:
    """Table 1's structural columns for one seed (SPEC 2.9; averages over macroclassifiers [A]).

    Device side. Returns scalars: macroclassifiers, microclassifiers, connected (mean connected
    hidden neurons), hidden (mean alive hidden neurons), connectivity (% of live legal links that
    are enabled), and mu, psi, omega, tau (mean rates).
    """
    h = pop.net.node_alive.shape[-1]
    alive = pop.alive
    n_macro = jnp.sum(alive)
    denom = jnp.maximum(n_macro, 1).astype(jnp.float32)

    def mean(v):  # tree_sum: the same figure whatever the batch of seeds (jaxlcs.numerics)
        return tree_sum(jnp.where(alive, v, 0.0).astype(jnp.float32)) / denom

    legal = jnp.asarray(legal_links(kind, n_inputs, h))
    live = live_links(legal, pop.net.node_alive, n_inputs)
    n_live = jnp.sum(live, axis=(-2, -1))
    n_on = jnp.sum(pop.net.enabled & live, axis=(-2, -1))
    connectivity = 100.0 * n_on / jnp.maximum(n_live, 1)
    connected = jnp.sum(connected_hidden(pop.net.enabled, pop.net.node_alive, n_inputs), axis=-1)
    out = {
        "macroclassifiers": n_macro,
        "microclassifiers": jnp.sum(jnp.where(alive, pop.num, 0)),
        "connected": mean(connected),
        "hidden": mean(jnp.sum(pop.net.node_alive, axis=-1)),
        "connectivity": mean(connectivity),
    }
    for i, name in enumerate(("mu", "psi", "omega", "tau")):
        out[name] = mean(pop.rates[:, i])
    return out
