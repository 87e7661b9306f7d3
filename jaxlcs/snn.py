"""Leaky integrate-and-fire classifier networks (paper Sect. 4 "SNN Classifiers", eqs. 2-3;
SPEC 2.3-2.5, 2.7). Device side: every function here is pure and jittable.

A network follows the padded layout of `jaxlcs.population.Networks` (links ``[target, source]``,
targets = H hidden then O outputs, sources = I inputs then H hidden). One *sub-step* updates, in
order, the input neurons (current = the scaled input value), the hidden neurons (current = spikes of
this sub-step's inputs plus spikes of the previous sub-step's hidden neurons, self-loops included)
and the outputs (current = this sub-step's hidden spikes). A hidden neuron's sign applies to its
outgoing spikes; inputs and outputs are excitatory; dead hidden neurons never spike and their
membranes stay as they are. An evaluation presents the same input for `window` sub-steps and calls
an output high if it spiked at least `high_spikes` times (SPEC 2.5).

`SNNParams.input_current` (XCSFConfig.snn_input = "current", an ablation, not the paper) replaces
the input neurons' spikes by the input values themselves: each hidden neuron then gets
sum_i w_i x_i from the inputs at every sub-step, and the input membranes are left unused. From
fresh membranes SPEC 2.4's input neuron gives one of five spike trains over [0, 1] (the same
one for every input in [0.225, 0.701)), which the ablation measures (docs/findings.md).

The state carried between evaluations (TCS keeps it within a trial, non-TCS starts each evaluation
from `initial_state`; SPEC 2.7) is every membrane potential plus the hidden spikes of the last
sub-step, which the first sub-step of the next evaluation receives through the recurrent links.

Two implementations of the same dynamics:

- `step` / `rollout`: one classifier, in the cell style of spyx (``(x, state) -> (spikes, state)``,
  time in `lax.scan`). Clear, and what `vmap` gives for a handful of classifiers.
- `evaluate`: the population kernel, equal to ``vmap(rollout)`` but several times
  faster on CPU. XLA turns a vmapped per-classifier matvec into one small matrix product per
  classifier, and duplicates a sub-step's hidden currents into each of their consumers. The kernel
  therefore walks the population in blocks of `chunk` classifiers and moves each block to a tiled
  layout (``[tile, target, source, L]`` with L = `LANES` classifiers per tile: every multiply-add
  is a vector op over L classifiers, summed in source order) that stays in cache for all
  sub-steps, and applies the hidden signs to the spikes rather than to the weights. Inside a
  block each layer's membranes and spikes travel as one "packed" array, the membrane where the
  neuron did not spike and -1 where it did (membranes are never negative, eq. 2), and every
  packed array is a loop carry, so each layer's currents are computed once per sub-step. Under
  `vmap` over seeds (same constants) the seed axis is folded into the population, so S seeds of
  C classifiers run as one population of S*C. `experiments/bench/kernels.py` measures the
  alternatives against the previous kernel (classifier-last blocks of 32).

`evaluate` with `SNNParams.native` (XCSFConfig.snn_kernel, "auto" by default) runs the same
population kernel in C++ through the XLA FFI instead (`jaxlcs.native`): the same float32
operations in the same order, so the same results bit for bit, in 0.3-0.55x the time on CPU.
"""

from __future__ import annotations

import functools
import operator

import jax
import jax.numpy as jnp
from flax import struct

from jaxlcs import native
from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, Networks

# Classifiers per block of `evaluate`: 128 classifiers (8 tiles of 16) keep a block's weights
# (128 x 19 x 18 float32 = 175 KiB at H = 16) and their tiled copy in L2 for all sub-steps; 64-160
# measured alike, 192+ slower, and 32 (the previous kernel's L1-sized block) pays the per-block
# loop overhead 4 times as often (experiments/bench/kernels.py).
DEFAULT_CHUNK = 128
LANES = 16  # classifiers per tile: 16 float32 lanes (two AVX2 or one AVX-512 vector)
_SPIKED = -1.0  # packed value of a neuron that spiked this sub-step


@struct.dataclass
class SNNParams:
    """LIF constants (SPEC 2.4-2.5). Floats are traced leaves, so new values do not recompile;
    `window` and `high_spikes` set the rollout's length and are static."""

    a: jax.Array
    b: jax.Array
    c: jax.Array
    c_ini: jax.Array
    mthresh: jax.Array
    window: int = struct.field(pytree_node=False, default=5)
    high_spikes: int = struct.field(pytree_node=False, default=3)
    # XCSFConfig.snn_input == "current": the input values drive the hidden neurons directly
    # (weighted by the input links, every sub-step) instead of through LIF input neurons.
    input_current: bool = struct.field(pytree_node=False, default=False)
    # `evaluate` runs the native CPU kernel (`jaxlcs.native`, XCSFConfig.snn_kernel): equal
    # results, bit for bit.
    native: bool = struct.field(pytree_node=False, default=False)
    # Threads of the native kernel (XCSFConfig.snn_kernel_threads): 0 = XLA's CPU thread pool.
    threads: int = struct.field(pytree_node=False, default=0)

    @classmethod
    def from_config(cls, config: XCSFConfig) -> SNNParams:
        """The paper's constants (or a variant) from a validated config, as float32 scalars."""

        def f32(v: float) -> jax.Array:
            return jnp.asarray(v, jnp.float32)

        return cls(
            a=f32(config.snn_a),
            b=f32(config.snn_b),
            c=f32(config.snn_c),
            c_ini=f32(config.snn_c_ini),
            mthresh=f32(config.snn_mthresh),
            window=config.window,
            high_spikes=config.high_spikes,
            input_current=config.snn_input == "current",
            native=native.use_native(config.snn_kernel),
            threads=config.snn_kernel_threads,
        )


@struct.dataclass
class SNNState:
    """Membranes and last hidden spikes. Shapes for C classifiers (no leading axis for one):

    membrane:      [C, I+H+O] float32, inputs then hidden then outputs, always >= 0
    hidden_spikes: [C, H] bool, hidden spikes of the last sub-step (act through recurrent links);
                   a neuron that spiked has membrane c (eq. 3), which `evaluate` relies on
    """

    membrane: jax.Array
    hidden_spikes: jax.Array


def initial_state(
    n_classifiers: int, n_inputs: int, max_hidden: int, c_ini: float | jax.Array
) -> SNNState:
    """Fresh state: every membrane at c_ini, no spikes (SPEC 2.7; paper Sect. 4 bootstrapping)."""
    n = n_inputs + max_hidden + N_OUTPUTS
    return SNNState(
        membrane=jnp.full((n_classifiers, n), c_ini, jnp.float32),
        hidden_spikes=jnp.zeros((n_classifiers, max_hidden), bool),
    )


def effective_weights(net: Networks) -> jax.Array:
    """Signed weights of the enabled links: [..., H+O, I+H] (weight * enabled * sign of the source).

    Inputs are excitatory; a hidden neuron's sign applies to its outgoing links (SPEC 2.3)."""
    sign = net.node_sign
    n_in = net.weights.shape[-1] - sign.shape[-1]
    source_sign = jnp.concatenate([jnp.ones(sign.shape[:-1] + (n_in,), sign.dtype), sign], axis=-1)
    return jnp.where(net.enabled, net.weights, 0.0) * source_sign[..., None, :]


def lif(m: jax.Array, current: jax.Array, params: SNNParams) -> tuple[jax.Array, jax.Array]:
    """The neuron model: one LIF update of membranes `m` [...] under `current` [...].

    Returns (spiked [...] bool, new membranes [...])."""
    # eq. 2 (LIF), clamped at 0 because "m is always > 0" (paper Sect. 4)
    m = jnp.maximum(0.0, m + current + params.a - params.b * m)
    spiked = m > params.mthresh
    return spiked, jnp.where(spiked, params.c, m)  # eq. 3 (reset to c)


def step(
    w_eff: jax.Array, alive: jax.Array, x: jax.Array, state: SNNState, params: SNNParams
) -> tuple[jax.Array, SNNState]:
    """One sub-step of one classifier (spyx cell style).

    w_eff: [H+O, I+H] from `effective_weights`; alive: [H] bool; x: [I] in [0, 1];
    state: SNNState without a leading axis. Returns (output spikes [O] bool, new state).
    """
    n_hidden = alive.shape[-1]
    n_in = x.shape[-1]
    m_in, m_hid, m_out = jnp.split(state.membrane, [n_in, n_in + n_hidden])
    if params.input_current:  # the inputs are currents; the input membranes stay as they are
        drive = x.astype(jnp.float32)
    else:
        s_in, m_in = lif(m_in, x, params)
        drive = s_in.astype(jnp.float32)
    # Inputs act in this sub-step, hidden spikes through the recurrent links one sub-step later.
    # A dead neuron never spikes, whatever the state says.
    source = jnp.concatenate([drive, (state.hidden_spikes & alive).astype(jnp.float32)])
    s_hid, m_hid_new = lif(m_hid, w_eff[:n_hidden] @ source, params)
    s_hid = s_hid & alive
    m_hid = jnp.where(alive, m_hid_new, m_hid)
    s_out, m_out = lif(m_out, w_eff[n_hidden:, n_in:] @ s_hid.astype(jnp.float32), params)
    return s_out, SNNState(jnp.concatenate([m_in, m_hid, m_out]), s_hid)


def rollout(
    net: Networks, x: jax.Array, state: SNNState, params: SNNParams, unroll: int | bool = 1
) -> tuple[jax.Array, SNNState]:
    """One evaluation (`window` sub-steps on the same input) of one classifier.

    net: Networks without a leading axis; x: [I]; state: SNNState without a leading axis;
    `unroll` (static) is passed to the sub-step `lax.scan`.
    Returns (output spike counts [O] int32, new state).
    """
    w_eff = effective_weights(net)

    def body(carry, _):
        counts, st = carry
        spikes, st = step(w_eff, net.node_alive, x, st, params)
        return (counts + spikes, st), None

    (counts, state), _ = jax.lax.scan(
        body,
        (jnp.zeros(N_OUTPUTS, jnp.int32), state),
        None,
        length=params.window,
        unroll=unroll,
    )
    return counts, state


def _lif_packed(
    packed: jax.Array, current: jax.Array, params: SNNParams, alive: jax.Array | None = None
) -> jax.Array:
    """`lif` on packed membranes: unpack, update, pack. Dead neurons keep their value."""
    m = jnp.where(packed == _SPIKED, params.c, packed)
    spiked, m_new = lif(m, current, params)
    out = jnp.where(spiked, _SPIKED, m_new)
    return out if alive is None else jnp.where(alive, out, m)


def _matvec(w: jax.Array, s: jax.Array) -> jax.Array:
    """Per-classifier matvec in tiled layout: w [n, T, K, L], s [n, K, L] -> [n, T, L].

    The products are summed in source order, one vector op over L classifiers each."""
    return functools.reduce(operator.add, [w[:, :, k] * s[:, None, k] for k in range(s.shape[1])])


def _tile(a: jax.Array, lanes: int) -> jax.Array:
    """[B, n] classifier-first -> [B / lanes, n, lanes] tiles (classifier-last within a tile)."""
    return jnp.swapaxes(a.reshape(a.shape[0] // lanes, lanes, -1), 1, 2)


def _untile(a: jax.Array) -> jax.Array:
    """Inverse of `_tile`."""
    return jnp.swapaxes(a, 1, 2).reshape(a.shape[0] * a.shape[2], -1)


def _block_rollout(
    w_t: jax.Array,
    gain: jax.Array,
    packed: jax.Array,
    x: jax.Array,
    *,
    params: SNNParams,
    unroll: int | bool,
) -> tuple[jax.Array, jax.Array]:
    """One evaluation of a block of classifiers in tiled layout (n tiles of L classifiers).

    w_t: [n, H+O, I+H, L] weights of the enabled links (unsigned); gain: [n, H, L] sign of each
    live hidden neuron, 0 for a dead one; packed: [n, I+H+O, L] packed membranes, the hidden ones
    carrying the spikes of the sub-step before; x: [n, I, L] inputs (or [1, I, 1] shared).
    Returns (counts [n, O, L] int32, packed [n, I+H+O, L]).
    """
    n_hidden = gain.shape[1]
    n_in = x.shape[1]
    alive = gain != 0.0

    # The weight slices are taken where they are used, inside the loop, so that XLA reads them
    # from the block's one materialised w_t instead of recomputing the layout change per slice.
    def output(p_out, p_hid):
        current = _matvec(w_t[:, n_hidden:, n_in:], jnp.where(p_hid == _SPIKED, gain, 0.0))
        return _lif_packed(p_out, current, params)

    def hidden(p_in, p_hid):
        if params.input_current:  # the inputs drive the hidden neurons; p_in stays as it is
            drive = x
        else:
            p_in = _lif_packed(p_in, x, params)
            drive = (p_in == _SPIKED).astype(jnp.float32)
        current = _matvec(w_t[:, :n_hidden, :n_in], drive) + _matvec(
            w_t[:, :n_hidden, n_in:], jnp.where(p_hid == _SPIKED, gain, 0.0)
        )
        return p_in, _lif_packed(p_hid, current, params, alive)

    # Iteration k finishes sub-step k-1 (outputs; nothing to finish at k = 0) and runs the inputs
    # and hidden neurons of sub-step k. Every packed array is then a loop carry, which XLA
    # materialises once instead of fusing its computation into each of its users.
    def body(carry, k):
        p_in, p_hid, p_out, counts = carry
        new_out = output(p_out, p_hid)
        spiked = (new_out == _SPIKED) & (k > 0)
        p_out = jnp.where(k > 0, new_out, p_out)
        p_in, p_hid = hidden(p_in, p_hid)
        return (p_in, p_hid, p_out, counts + spiked), None

    p_in, p_hid, p_out = jnp.split(packed, [n_in, n_in + n_hidden], axis=1)
    init = (p_in, p_hid, p_out, jnp.zeros(p_out.shape, jnp.int32))
    (p_in, p_hid, p_out, counts), _ = jax.lax.scan(
        body, init, jnp.arange(params.window), unroll=unroll
    )
    p_out = output(p_out, p_hid)
    counts = counts + (p_out == _SPIKED)
    return counts, jnp.concatenate([p_in, p_hid, p_out], axis=1)


def _evaluate_population(
    net: Networks, x: jax.Array, state: SNNState, params: SNNParams, chunk: int, unroll: int | bool
) -> tuple[jax.Array, jax.Array, SNNState]:
    """`evaluate` for one population; x: [I] shared, or [C, I] one input per classifier."""
    n_classifiers, n_targets, n_sources = net.weights.shape
    n_hidden = net.node_alive.shape[-1]
    n_in = n_sources - n_hidden
    block = min(chunk, n_classifiers)
    lanes = LANES if block % LANES == 0 else block
    n_blocks = -(-n_classifiers // block)
    # A carried spike is a reset membrane (eq. 3), so (membrane, spike) packs without loss; a
    # dead neuron never spikes, whatever the state says.
    gain = jnp.where(net.node_alive, net.node_sign, 0.0)
    m_hid = state.membrane[:, n_in : n_in + n_hidden]
    m_hid = jnp.where(state.hidden_spikes & net.node_alive, _SPIKED, m_hid)
    packed = state.membrane.at[:, n_in : n_in + n_hidden].set(m_hid)
    per_classifier = x.ndim == 2
    x_shared = None if per_classifier else x[None, :, None]

    def body(i, outs):
        # The last block is shifted back to end at C; its overlap is recomputed from the inputs
        # and written again with the same values, so C need not be a multiple of the block.
        start = jnp.minimum(i * block, n_classifiers - block)
        weights, enabled, gain_b, packed_b = (
            jax.lax.dynamic_slice_in_dim(a, start, block, 0)
            for a in (net.weights, net.enabled, gain, packed)
        )
        # The weights of the enabled links, moved to tiles [n, target, source, L]. The hidden
        # signs are applied to the spikes instead (same products: sign and spike are exact in
        # float32), which keeps this layout change a plain select-and-transpose. It is written
        # as a 2-D transpose of each tile ([L, target*source] -> [target*source, L]): XLA's CPU
        # code for it, and for the rollout loop that reads it, took 0.72-0.85x the time of the
        # 4-D transpose [n, L, target, source] -> [n, target, source, L] (equal results;
        # `experiments/bench/kernels.py --profile` prints the kernel's ops).
        w_t = jnp.where(enabled, weights, 0.0).reshape(block // lanes, lanes, -1)
        w_t = jnp.swapaxes(w_t, 1, 2).reshape(block // lanes, n_targets, n_sources, lanes)
        x_b = (
            _tile(jax.lax.dynamic_slice_in_dim(x, start, block, 0), lanes)
            if per_classifier
            else x_shared
        )
        res = _block_rollout(
            w_t,
            _tile(gain_b, lanes),
            _tile(packed_b, lanes),
            x_b,
            params=params,
            unroll=unroll,
        )
        return tuple(
            jax.lax.dynamic_update_slice_in_dim(o, _untile(r), start, 0)
            for o, r in zip(outs, res, strict=True)
        )

    init = (jnp.zeros((n_classifiers, N_OUTPUTS), jnp.int32), packed)
    counts, packed = jax.lax.fori_loop(0, n_blocks, body, init)
    state = SNNState(
        membrane=jnp.where(packed == _SPIKED, params.c, packed),
        hidden_spikes=packed[:, n_in : n_in + n_hidden] == _SPIKED,
    )
    return counts >= params.high_spikes, counts, state


@functools.cache
def _kernel(chunk: int, unroll: int | bool, use_native: bool = False):
    """`_evaluate_population` (or, with `use_native`, `native.lif_population`) whose vmap over
    seeds folds the seed axis into the population: S populations of C under the same constants
    are one population of S*C (each classifier with its seed's input), one loop over blocks (or
    one native call) instead of a batched loop over S-fold blocks."""
    if use_native:
        plain = native.lif_population
    else:
        plain = functools.partial(_evaluate_population, chunk=chunk, unroll=unroll)

    @jax.custom_batching.custom_vmap
    def kernel(net, x, state, params):
        return plain(net, x, state, params)

    @kernel.def_vmap
    def fold(axis_size, in_batched, net, x, state, params):
        net_b, x_b, state_b, params_b = in_batched
        out_batched = (True, True, SNNState(True, True))
        if any(jax.tree.leaves(params_b)) or not all(jax.tree.leaves(net_b)):
            # Per-seed constants or one shared population: ordinary batching.
            in_axes = jax.tree.map(lambda b: 0 if b else None, tuple(in_batched))
            return jax.vmap(plain, in_axes=in_axes)(net, x, state, params), out_batched
        n = net.weights.shape[1]

        def stacked(a, batched):
            return a if batched else jnp.broadcast_to(a, (axis_size,) + a.shape)

        def folded(a):
            return a.reshape((axis_size * a.shape[1],) + a.shape[2:])

        x = stacked(x, x_b)
        x = jnp.broadcast_to(x[:, None], (axis_size, n) + x.shape[1:]) if x.ndim == 2 else x
        state = jax.tree.map(stacked, state, state_b)
        out = kernel(*(jax.tree.map(folded, a) for a in (net, x, state)), params)
        return jax.tree.map(lambda a: a.reshape((axis_size, n) + a.shape[1:]), out), out_batched

    return kernel


def evaluate(
    net: Networks,
    x: jax.Array,
    state: SNNState,
    params: SNNParams,
    chunk: int = DEFAULT_CHUNK,
    unroll: int | bool = 1,
) -> tuple[jax.Array, jax.Array, SNNState]:
    """One evaluation of every classifier of a population on the same input.

    net: Networks with leading axis C; x: [I] in [0, 1]; state: SNNState with leading axis C.
    `chunk` (classifiers per block) and `unroll` (of the sub-step scan) are static tuning knobs
    of the XLA kernel; with `params.native` the native kernel runs instead (same results).
    Returns (high [C, O] bool, spike counts [C, O] int32, new state): the result of
    ``jax.vmap(rollout, (0, None, 0, None))``. Add a vmap for a leading seed axis.
    """
    return _kernel(chunk, unroll, params.native)(net, x, state, params)
