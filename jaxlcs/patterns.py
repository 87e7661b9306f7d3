"""Pattern tables: a fresh-membrane spiking classifier's match and action as one lookup per step.

Why it is exact. From fresh membranes (every non-TCS evaluation, SPEC 2.7) an SNN classifier sees
its input x only through the spike trains of its input neurons (SPEC 2.4): each input neuron gets
the input value as current for `window` sub-steps, and the hidden neurons get its spikes, 0 or 1.
Two inputs whose every input neuron fires the same train therefore give the same output spikes,
bit for bit, whatever the weights. A neuron's train takes few values over [0, 1] (five at the
paper's constants, docs/findings.md), so a classifier's high bits [3] on any input are a function
of the pattern of trains, one of P = K^I (25 for the grid and mountain car). A table [C, P] of
each classifier's high bits, filled when the classifier is born (covering, GA insertion),
replaces the rollout of the whole population at every step by one gather.

Where it is not exact it is not used: the step evaluates the population as before whenever the
input's pattern is uncertain, which is when some input membrane lies within `MARGIN` of the
threshold at some sub-step (float32 rounding of a few ulps, or a fused multiply-add, could then
flip a spike), or its train is not among the K found over [0, 1] (an input outside [0, 1]).
The K trains, and a representative input for each (the one furthest from every threshold), come
from a scan of [0, 1] on the host in float64; the table of a classifier is its evaluation on the
representatives by the same kernel as the population's evaluation (`networks.evaluate`).

Tables are built only where all of this holds: spiking nets, no TCS (whose membranes persist
within a trial), input neurons (not the "current" ablation), and at most `MAX_PATTERNS` patterns.
`XCSFConfig.eval_cache` = False switches them off (the evaluation the tables replace).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from jaxlcs.config import XCSFConfig

MAX_PATTERNS = 4096  # P above this: no tables (memory C * P bytes per seed)
MAX_WINDOW = 16  # trains are coded as `window`-bit integers
SCAN_POINTS = 1 << 20  # inputs scanned over [0, 1] to find the reachable trains
# An input membrane closer than this to the threshold at some sub-step makes the pattern
# uncertain. The float32 trajectory of the kernel differs from a float64 one by a few ulps of
# values of order 1 per sub-step (< 1e-6 over 16 sub-steps), far below it.
MARGIN = 1e-4


@dataclass(frozen=True)
class PatternSet:
    """The reachable trains of one input neuron and the pattern layout (host side, static).

    codes: [K] the trains as integers (bit k: a spike at sub-step k), sorted; reps: [K] float32 a
    representative input of each; n_inputs: I; then the LIF constants and window they hold for.
    A pattern is sum_i K^i * position(train of input i) in `codes`, P = K^I in all.
    """

    codes: tuple[int, ...]
    reps: tuple[float, ...]
    n_inputs: int
    a: float
    b: float
    c: float
    c_ini: float
    mthresh: float
    window: int

    @property
    def n_codes(self) -> int:
        return len(self.codes)

    @property
    def n_patterns(self) -> int:
        return self.n_codes**self.n_inputs

    def lookup(self) -> np.ndarray:
        """[2^window] int32: the position of every train in `codes`, -1 for one not there."""
        table = np.full(1 << self.window, -1, np.int32)
        table[list(self.codes)] = np.arange(self.n_codes, dtype=np.int32)
        return table

    def inputs(self) -> np.ndarray:
        """[P, I] float32: a representative input of every pattern, in pattern order."""
        reps = np.asarray(self.reps, np.float32)
        idx = np.arange(self.n_patterns)
        digits = [(idx // self.n_codes**i) % self.n_codes for i in range(self.n_inputs)]
        return np.stack([reps[d] for d in digits], axis=-1)


def trains(x, a, b, c, c_ini, mthresh, window: int, xp=np):
    """Train codes and margins of input neurons driven by x (elementwise, numpy or jax).

    Returns (code [...] int32, margin [...]: the smallest |m - mthresh| over the sub-steps),
    eq. 2-3 as the kernels compute them: m <- max(0, m + x + a - b m), a spike where m > mthresh,
    then m <- c."""
    m = xp.full(xp.shape(x), c_ini, dtype=x.dtype)
    code = xp.zeros(xp.shape(x), dtype=xp.int32)
    margin = xp.full(xp.shape(x), np.inf, dtype=x.dtype)
    for k in range(window):
        m = xp.maximum(0.0, m + x + a - b * m)
        margin = xp.minimum(margin, xp.abs(m - mthresh))
        spiked = m > mthresh
        code = code | (spiked.astype(xp.int32) << k)
        m = xp.where(spiked, c, m)
    return code, margin


@functools.cache
def _scan(a: float, b: float, c: float, c_ini: float, mthresh: float, window: int):
    """Host side, float64: the trains over a grid of [0, 1] and a representative of each."""
    x = np.linspace(0.0, 1.0, SCAN_POINTS, dtype=np.float64)
    code, margin = trains(x, a, b, c, c_ini, mthresh, window)
    codes, reps = [], []
    for value in np.unique(code):
        at = np.flatnonzero(code == value)
        best = at[np.argmax(margin[at])]
        codes.append(int(value))
        reps.append(float(np.float32(x[best])))
    return tuple(codes), tuple(reps)


def for_config(config: XCSFConfig, n_inputs: int) -> PatternSet | None:
    """The pattern set of a config, or None where tables do not apply (module docstring)."""
    if not (
        config.eval_cache
        and config.net == "snn"
        and not config.tcs
        and config.snn_input == "neurons"
        and config.window <= MAX_WINDOW
    ):
        return None
    consts = (config.snn_a, config.snn_b, config.snn_c, config.snn_c_ini, config.snn_mthresh)
    codes, reps = _scan(*consts, config.window)
    ps = PatternSet(codes, reps, n_inputs, *consts, config.window)
    return ps if ps.n_patterns <= MAX_PATTERNS else None


def pattern_of(ps: PatternSet, x: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Device side: (pattern int32 [], certain bool []) of input x [I] (module docstring)."""
    f32 = jnp.float32
    code, margin = trains(
        x.astype(f32),
        f32(ps.a),
        f32(ps.b),
        f32(ps.c),
        f32(ps.c_ini),
        f32(ps.mthresh),
        ps.window,
        xp=jnp,
    )
    pos = jnp.asarray(ps.lookup())[code]
    weights = jnp.asarray(ps.n_codes ** np.arange(ps.n_inputs), jnp.int32)
    certain = jnp.all(pos >= 0) & jnp.all(margin > MARGIN)
    return jnp.sum(jnp.maximum(pos, 0) * weights), certain


def encode(high: jax.Array) -> jax.Array:
    """High bits [..., 3] -> uint8 [...] (bit j: output j high)."""
    bits = high.astype(jnp.uint8)
    return bits[..., 0] | (bits[..., 1] << 1) | (bits[..., 2] << 2)


def decode(code: jax.Array) -> jax.Array:
    """uint8 [...] -> high bits [..., 3]; inverse of `encode`."""
    return jnp.stack([(code >> j) & 1 for j in range(3)], axis=-1).astype(bool)
