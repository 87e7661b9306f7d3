"""Device side of N-XCSF: match sets with covering, the prediction array, action choice, the
reinforcement update, deletion and offspring insertion, and the per-step kernel (the multistep XCS
loop, or the TCS loop when `config.tcs`, with its set logic in `jaxlcs.tcs`).

Every function here is pure and jittable and acts on ONE seed's population; the runner
(`jaxlcs.runner`) vmaps them over the seed axis. Host-side work (the GA's mutation operators) lives
in `jaxlcs.ga`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

import envs
from envs.base import action_decoding
from jaxlcs import mlp, native, networks, patterns, snn, tcs
from jaxlcs.actions import (  # noqa: F401 - part of this module's interface
    choose_action,
    max_prediction,
    predict,
    prediction_array,
)
from jaxlcs.config import XCSFConfig
from jaxlcs.numerics import reciprocal32, tree_sum
from jaxlcs.population import (
    N_OUTPUTS,
    Networks,
    Population,
    cache_shapes,
    random_networks,
    weights_hash,
)

EXPLORE, EXPLOIT, PROBE = 0, 1, 2


def decode_table(env) -> jax.Array:
    """SPEC 2.6: the env action of each (out1, out2) code (H,H)=0, (H,L)=1, (L,H)=2, (L,L)=3, as
    an int32 array [4], from an env object (`envs.base.action_decoding`) or a registered name."""
    if isinstance(env, str):
        env = envs.shared(env)
    return jnp.asarray(action_decoding(env), jnp.int32)


# --------------------------------------------------------------------------------------------
# Networks -> match and action


def evaluate(net: Networks, x: jax.Array, config: XCSFConfig, n_inputs: int) -> jax.Array:
    """High bits [C, 3] of every network on input x [I], membranes fresh (non-TCS, SPEC 2.7)."""
    n = net.node_alive.shape[0]
    state = networks.initial_state(config.net, n, n_inputs, config)
    high, _ = networks.evaluate(config.net, net, x, state, config)
    return high


def match_and_act(
    net: Networks, alive: jax.Array, x: jax.Array, table: jax.Array, config: XCSFConfig
) -> tuple[jax.Array, jax.Array]:
    """Match mask [C] and advocated env action [C] on x (SPEC 1.2, 2.6)."""
    return read_out(evaluate(net, x, config, x.shape[-1]), alive, table)


def read_out(high: jax.Array, alive: jax.Array, table: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Match mask [C] and advocated env action [C] from high bits [C, 3] (SPEC 1.2, 2.6)."""
    return alive & networks.matches(high), table[networks.decode(high)]


def pattern_tables(net_rows: Networks, config: XCSFConfig, n_inputs: int) -> jax.Array:
    """[R, P] uint8: the pattern tables of R networks (`jaxlcs.patterns`), each network
    evaluated from fresh membranes on a representative input of every pattern, by the kernel
    that evaluates the population (`networks.evaluate`, one input per classifier)."""
    ps = patterns.for_config(config, n_inputs)
    n_rows, n_pat = net_rows.node_alive.shape[0], ps.n_patterns
    copies = jax.tree.map(lambda a: jnp.repeat(a, n_pat, axis=0), net_rows)
    x = jnp.tile(jnp.asarray(ps.inputs()), (n_rows, 1))
    state = networks.initial_state(config.net, n_rows * n_pat, n_inputs, config)
    high, _ = networks.evaluate(config.net, copies, x, state, config)
    return patterns.encode(high).reshape(n_rows, n_pat)


def cache_rows(net_rows: Networks, config: XCSFConfig, n_inputs: int) -> dict | None:
    """The evaluation cache (`Population.cache`) of R networks, {name: [R, ...]}, or None where
    the config has none (`population.cache_shapes`)."""
    shapes = cache_shapes(config, n_inputs)
    if shapes is None:
        return None
    if "table" in shapes:
        return {"table": pattern_tables(net_rows, config, n_inputs)}
    return mlp.cached_weights(net_rows)


def with_cache(pop: Population, config: XCSFConfig, n_inputs: int) -> Population:
    """`pop` with every row's evaluation cache (re)built where the config has one, else as it
    is: for a population whose networks were replaced wholesale (which drops the cache)."""
    if cache_shapes(config, n_inputs) is None:
        return pop
    # In blocks of 256 rows, so that the evaluation's working set stays small.
    c = pop.capacity
    block = min(256, c)
    starts = list(range(0, c - block + 1, block))
    if starts[-1] + block < c:
        starts.append(c - block)
    cache = None
    for s in starts:
        rows = cache_rows(jax.tree.map(lambda a, s=s: a[s : s + block], pop.net), config, n_inputs)
        if cache is None:
            cache = {k: jnp.zeros((c,) + v.shape[1:], v.dtype) for k, v in rows.items()}
        cache = {k: cache[k].at[s : s + block].set(rows[k]) for k in cache}
    return pop.replace(cache=cache)


def population_read_out(
    pop: Population, x: jax.Array, config: XCSFConfig, table: jax.Array
) -> tuple[jax.Array, jax.Array]:
    """`read_out(population_high(...))`: match mask [C] and advocated action [C] of every
    classifier on x, membranes fresh. A spiking population with pattern tables reads both from
    its classifiers' output codes (`patterns.encode`) without unpacking them into [C, 3] bits."""
    if pop.cache is None or config.net == "mlp":
        return read_out(population_high(pop, x, config), pop.alive, table)
    code = _population_codes(pop, x, config)
    # decode(high) = 2 (1 - b0) + (1 - b1) for the code's bits b0 (out1) and b1 (out2).
    lut = table[jnp.array([3 - 2 * (c & 1) - (c >> 1) for c in range(4)], jnp.int32)]
    match = pop.alive & ((code & 4) == 0)  # the don't-match neuron (bit 2) is low
    return match, lut[(code & 3).astype(jnp.int32)]


def _population_codes(pop: Population, x: jax.Array, config: XCSFConfig) -> jax.Array:
    """Output codes [C] uint8 of a spiking population with pattern tables on x: the table entry
    of x's pattern where it is certain, else the fresh-membrane evaluation's (`evaluate_if`)."""
    n_inputs = x.shape[-1]
    ps = patterns.for_config(config, n_inputs)
    p, certain = patterns.pattern_of(ps, x)
    looked_up = jnp.take(pop.cache["table"], p, axis=1)

    # The fallback builds its fresh membranes inside its loop, from the loop's round counter (a
    # float32 0): built outside, they would be filled at every step; a body that did not
    # depend on its carry would be hoisted out of the loop by XLA, and run at every step.
    def fresh(zero):
        c_ini = jnp.float32(config.snn_c_ini) + zero
        return snn.initial_state(pop.capacity, n_inputs, config.max_hidden, c_ini)

    evaluated, _ = evaluate_if(~certain, pop.net, x, fresh, config)
    return jnp.where(certain, looked_up, patterns.encode(evaluated))


def population_high(pop: Population, x: jax.Array, config: XCSFConfig) -> jax.Array:
    """High bits [C, 3] of every classifier on x [I], membranes fresh (non-TCS, SPEC 2.7), from
    the evaluation cache where the population has one: the MLP's forward pass from its cached
    weights (the same operations), or for the SNN one gather from the pattern tables where x's
    pattern is certain, else (`evaluate_if`: only when some seed needs it) the evaluation of
    every network."""
    n_inputs = x.shape[-1]
    if pop.cache is None:
        return evaluate(pop.net, x, config, n_inputs)
    if config.net == "mlp":
        return mlp.evaluate_cached(pop.cache, pop.net, x)
    return patterns.decode(_population_codes(pop, x, config))


def write_cache(
    cache: dict | None,
    slots: jax.Array,
    net_rows: Networks,
    config: XCSFConfig,
    n_inputs: int,
    seed: jax.Array | None = None,
) -> dict | None:
    """`cache` with the evaluation caches of the networks `write_networks` writes (same slots,
    same order: a later write to a slot wins); None stays None."""
    if cache is None:
        return None
    new = cache_rows(_offspring_rows(net_rows), config, n_inputs)
    return _write_rows(cache, slots, new, seed)


# The members of a TCS set in control are evaluated this many at a time, gathered from the
# population: once its [M] has formed, a set is mostly a handful of classifiers (docs/findings.md).
MEMBER_CHUNK = 64


def evaluate_rows(
    net: Networks,
    x: jax.Array,
    state,
    rows: jax.Array,
    config: XCSFConfig,
    chunk: int = MEMBER_CHUNK,
):
    """`networks.evaluate` of the classifiers in `rows` [C] only, from `state`: they are
    gathered `chunk` at a time, in as many rounds as they need (none for no rows). Returns (high
    [C, 3], state): False and the given state where a classifier is not in `rows`."""
    n = rows.shape[0]
    count = jnp.sum(rows)
    # Row indices first, then n (out of range: clipped when gathered, dropped when written).
    order = jnp.nonzero(rows, size=n + chunk, fill_value=n)[0]

    def cond(carry):
        return carry[0] * chunk < count

    def body(carry):
        i, high, st = carry
        idx = jax.lax.dynamic_slice_in_dim(order, i * chunk, chunk)
        take = lambda a: jnp.take(a, idx, axis=0, mode="clip")  # noqa: E731
        h, new = networks.evaluate(
            config.net, jax.tree.map(take, net), x, jax.tree.map(take, st), config
        )
        put = lambda a, v: a.at[idx].set(v, mode="drop")  # noqa: E731
        return i + 1, put(high, h), jax.tree.map(put, st, new)

    init = (jnp.int32(0), jnp.zeros((n, N_OUTPUTS), bool), state)
    _, high, state = jax.lax.while_loop(cond, body, init)
    return high, state


def evaluate_if(pred: jax.Array, net: Networks, x: jax.Array, state, config: XCSFConfig):
    """`networks.evaluate` of everyone where `pred`, else (all False, `state`). A loop of at
    most one round rather than a select: under `vmap` over seeds it runs only when some seed
    needs it. `state` may be a function of a float32 zero (the round counter, so that it is
    built inside the loop) returning the state to evaluate from; the state returned is then
    None."""
    n = net.node_alive.shape[0]

    def cond(carry):
        return (carry[0] == 0) & pred

    if callable(state):

        def body_built(carry):
            built = state(carry[0].astype(jnp.float32) * jnp.float32(0))
            return jnp.int32(1), networks.evaluate(config.net, net, x, built, config)[0]

        init = (jnp.int32(0), jnp.zeros((n, N_OUTPUTS), bool))
        return jax.lax.while_loop(cond, body_built, init)[1], None

    def body(carry):
        high, st = networks.evaluate(config.net, net, x, carry[2], config)
        return jnp.int32(1), high, st

    init = (jnp.int32(0), jnp.zeros((n, N_OUTPUTS), bool), state)
    _, high, state = jax.lax.while_loop(cond, body, init)
    return high, state


# --------------------------------------------------------------------------------------------
# Prediction and action choice


# --------------------------------------------------------------------------------------------
# Reinforcement (SPEC 1.9-1.11)


def update_set(
    pop: Population, in_set: jax.Array, x: jax.Array, payoff: jax.Array, config: XCSFConfig
) -> Population:
    """Update the classifiers of the set mask [C] with payoff P, predictions taken at x.

    Order [BW]: exp, NLMS weights, error (against the updated prediction, as [BW] updates p before
    eps; against the prediction before the update under config.error_order
    "before_prediction", as xcsf), action-set size, then fitness. MAM: while exp < 1/beta, eps
    and as use 1/exp.

    The arithmetic is written as XLA's CPU code computes it once optimised (a division by a
    constant or a scalar becomes a product with its reciprocal), so that the unoptimised
    compile and the native kernel (`native.set_update`, `XCSFConfig.update_kernel`) compute the
    same roundings. With the native kernel only the set's members are computed.
    """
    f32 = pop.error.dtype
    xt = jnp.concatenate([jnp.full((1,), config.x0, f32), x.astype(f32)])
    # SPEC 1.10 NLMS: w <- w + eta (P - p) x~ / |x~|^2, eta / |x~|^2 as XLA's optimised code
    # computes it: (1 / |x~|^2) * eta
    scale = (1.0 / jnp.sum(xt * xt)) * config.eta
    if native.use_native(config.update_kernel, "update_kernel"):
        return native.set_update(pop, in_set, xt, scale, payoff, config)
    exp = jnp.where(in_set, pop.exp + 1.0, pop.exp)
    p_old = pop.pred_w @ xt
    step = (payoff - p_old) * scale
    pred_w = jnp.where(in_set[:, None], pop.pred_w + step[:, None] * xt[None, :], pop.pred_w)
    # The error against the updated prediction ([BW]), or the one before it (xcsf).
    p_err = pred_w @ xt if config.error_order == "after_prediction" else p_old
    rate = jnp.where(exp < 1.0 / config.beta, 1.0 / jnp.maximum(exp, 1.0), config.beta)
    error = jnp.where(in_set, pop.error + rate * (jnp.abs(payoff - p_err) - pop.error), pop.error)
    set_num = jnp.sum(jnp.where(in_set, pop.num, 0)).astype(f32)
    as_size = jnp.where(in_set, pop.as_size + rate * (set_num - pop.as_size), pop.as_size)
    # SPEC 1.11 accuracy and relative accuracy: alpha (eps / eps0)^-nu above eps0
    eps0 = config.eps0_abs
    ratio = jnp.maximum(error, eps0) * reciprocal32(eps0)
    kappa = jnp.where(error < eps0, 1.0, jnp.power(ratio, -config.nu) * config.alpha)
    kn = jnp.where(in_set, kappa * pop.num, 0.0)
    total = tree_sum(kn)
    rel = kn * (1.0 / jnp.where(total > 0, total, 1.0))
    fitness = jnp.where(in_set, pop.fitness + config.beta * (rel - pop.fitness), pop.fitness)
    return pop.replace(
        exp=exp, pred_w=pred_w, error=error, as_size=as_size, fitness=fitness.astype(f32)
    )


def ga_due(pop: Population, in_set: jax.Array, t: jax.Array, theta_ga: float) -> jax.Array:
    """SPEC 1.12: t - (numerosity-weighted mean ts of the set) > theta_GA, for a non-empty set."""
    num = jnp.where(in_set, pop.num, 0).astype(pop.ts.dtype)
    total = jnp.sum(num)
    mean_ts = tree_sum(num * pop.ts) / jnp.where(total > 0, total, 1.0)
    return (total > 0) & (t - mean_ts > theta_ga)


def _stack_draws(*draws):
    """(key, fitness, set) draws -> one tuple of stacked arrays (keys [n, ...], ...)."""
    return tuple(jnp.stack(parts) for parts in zip(*draws, strict=True))


def select_parents(key: jax.Array, fitness: jax.Array, in_set: jax.Array) -> jax.Array:
    """Two independent fitness-roulette picks from the set (SPEC 1.13): indices [2]."""
    w = jnp.where(in_set, fitness, 0.0)
    w = jnp.where(jnp.sum(w) > 0, w, in_set.astype(w.dtype))
    return jax.random.categorical(key, jnp.log(w), shape=(2,)).astype(jnp.int32)


# --------------------------------------------------------------------------------------------
# Deletion and insertion (SPEC 1.3, 1.15, 1.16)


def deletion_votes(pop: Population, config: XCSFConfig) -> jax.Array:
    """Deletion vote [C] (SPEC 1.16): as*num, times Fbar/(F/num) for experienced, unfit ones."""
    num = pop.num.astype(pop.fitness.dtype)
    total_num = jnp.sum(jnp.where(pop.alive, num, 0.0))
    fbar = tree_sum(jnp.where(pop.alive, pop.fitness, 0.0)) / jnp.maximum(total_num, 1.0)
    # A fitness of 0 gets a large finite vote, as in the host reference `ga.deletion_votes`.
    micro = jnp.maximum(pop.fitness / jnp.maximum(num, 1.0), jnp.finfo(jnp.float32).tiny)
    vote = pop.as_size * num
    low = (pop.exp > config.theta_del) & (micro < config.delta * fbar)
    vote = jnp.where(low, vote * fbar / micro, vote)
    return jnp.where(pop.alive, vote, 0.0)


def delete_until_full(
    pop: Population, key: jax.Array, n_max: int, config: XCSFConfig
) -> Population:
    """Delete micro-classifiers by roulette on the vote while sum(num) > N (SPEC 1.16).

    Only numerosity and the alive mask change, so only they are loop carries: under `vmap` over
    seeds the loop runs until every seed is done and selects each carry per seed at every
    iteration, which need not touch the networks."""

    def over(carry):
        num, _, _ = carry
        return jnp.sum(num) > n_max

    def delete_one(carry):
        num, alive, k = carry
        k, sub = jax.random.split(k)
        votes = deletion_votes(pop.replace(num=num, alive=alive), config)
        # A zero vote (as = 0) must still be deletable when it is all that is left.
        w = jnp.where(jnp.sum(votes) > 0, votes, alive.astype(votes.dtype))
        i = jax.random.categorical(sub, jnp.log(w))
        num = num.at[i].add(-1)
        return num, alive & (num > 0), k

    num, alive, _ = jax.lax.while_loop(over, delete_one, (pop.num, pop.alive, key))
    return pop.replace(num=num, alive=alive)


def first_free(alive: jax.Array) -> jax.Array:
    """Index of the first empty slot (the capacity guarantees one; SPEC 1.3, 1.16)."""
    return jnp.argmin(alive).astype(jnp.int32)


def write_row(
    pop: Population,
    i: jax.Array,
    net_row: Networks | None,
    rates_row: jax.Array,
    pred_w_row: jax.Array,
    error: jax.Array,
    fitness: jax.Array,
    as_size: jax.Array,
    ts: jax.Array,
    row_hash: jax.Array | None = None,
    cache_row: dict | None = None,
) -> Population:
    """Place a new classifier (num 1, exp 0) in slot i. An index >= capacity writes nothing, so
    callers skip a write with `jnp.where(ok, slot, capacity)` instead of selecting whole arrays.
    With `net_row` None the networks are left as they are (`insert_offspring_rows`), and
    `row_hash` (the weights_hash of the network the caller writes there) goes in `whash`; the
    caller writes its evaluation cache too (`write_cache`). With `net_row`, a population with
    an evaluation cache needs `cache_row`, the new network's (`cache_rows` of one row)."""

    def put(a, v):
        return a.at[i].set(v, mode="drop")

    cache = pop.cache
    if net_row is not None:
        row_hash = weights_hash(net_row.weights)
        if cache is not None:
            if cache_row is None:
                raise ValueError(
                    "write_row of a network into a population with an evaluation cache needs "
                    "its cache_row (xcsf.cache_rows)"
                )
            cache = {k: put(v, cache_row[k]) for k, v in cache.items()}
    elif row_hash is None:
        raise ValueError("write_row needs net_row or row_hash (the hash of what goes there)")
    return pop.replace(
        net=pop.net if net_row is None else jax.tree.map(put, pop.net, net_row),
        cache=cache,
        whash=put(pop.whash, row_hash),
        rates=put(pop.rates, rates_row),
        pred_w=put(pop.pred_w, pred_w_row),
        error=put(pop.error, error),
        fitness=put(pop.fitness, fitness),
        exp=put(pop.exp, 0.0),
        ts=put(pop.ts, ts),
        as_size=put(pop.as_size, as_size),
        num=put(pop.num, 1),
        alive=put(pop.alive, True),
    )


def identical(
    net: Networks,
    rates: jax.Array | None,
    net_rows: Networks,
    rates_rows: jax.Array | None,
    rows: jax.Array | None = None,
    hashes: jax.Array | None = None,
    seed: jax.Array | None = None,
) -> jax.Array:
    """[C, Q]: whether network c (and its rates, if given) equals row q, element for element
    (SPEC 1.15; networks are kept canonical, so element-wise equality is network equality).

    With `rows` [C] (bool), only those classifiers are compared (the others are False), and
    their weights' hashes (`population.weights_hash`, equal for equal weights; `hashes` [C] if
    the caller holds them, as `Population.whash`, else computed here) come first: only those
    whose hash equals an offspring's are compared in full, one per offspring and round, in as
    many rounds as the most crowded offspring needs (one, unless hashes collide or twins differ
    in their rates). Same result as comparing everyone, at a fraction of the reads: at N = 20000
    the full comparison was nearly all of a GA call's insertion, and hashing every weight then
    43% of what remained (docs/benchmarks.md).

    With `seed` (and `rows`), `net` has a leading seed axis and seed `seed`'s classifiers are
    compared (`rates`, `rows` and `hashes` are that seed's): the candidates are gathered from
    the batched arrays. Slicing the seed's networks out first made the check ~10x slower at
    N = 20000 (`Run._insert_at`; docs/benchmarks.md)."""
    if rows is None:
        if seed is not None:
            raise ValueError("identical: seed needs rows (the hashed comparison)")
        return _identical_dense(net, rates, net_rows, rates_rows)
    n, q = rows.shape[0], net_rows.weights.shape[0]
    if seed is None:
        offset, pool = 0, net
    else:  # one flat [S * C, ...] pool (a bitcast); seed s's classifier c at s * C + c
        offset = seed * n
        pool = jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), net)
        if hashes is None:
            hashes = weights_hash(net.weights[seed])
    hp = weights_hash(net.weights) if hashes is None else hashes
    hq = weights_hash(net_rows.weights)
    candidate = rows[:, None] & (hp[:, None] == hq[None])  # [n, q]
    count = jnp.max(jnp.sum(candidate, axis=0))
    cols = jnp.arange(q)

    # One candidate per offspring and round, the first left (an offspring has at most one
    # alive twin, so one round unless hashes collide): an argmax over the population instead
    # of compacting every offspring's candidates (a cumulative sum over C each).
    def body(carry):
        i, left, out = carry
        first = jnp.argmax(left, axis=0).astype(jnp.int32)  # [q]
        real = left[first, cols]
        take = lambda a, at=0: jnp.take(a, first + at, axis=0)  # noqa: E731
        net_c = jax.tree.map(lambda a: take(a, offset), pool)
        same = _identical_pairs(net_c, None if rates is None else take(rates), net_rows, rates_rows)
        at = jnp.where(real, first, n)
        return i + 1, left.at[first, cols].set(False), out.at[at, cols].set(same, mode="drop")

    init = (jnp.int32(0), candidate, jnp.zeros((n, q), bool))
    _, _, out = jax.lax.while_loop(lambda c: c[0] < count, body, init)
    return out


def _identical_pairs(net, rates, net_rows, rates_rows) -> jax.Array:
    """[R]: whether row r of `net` (and `rates`) equals row r of `net_rows` (`rates_rows`)."""

    def same(a, r):
        return jnp.all((a == r).reshape(a.shape[0], -1), axis=1)

    return _all_leaves(same, net, rates, net_rows, rates_rows)


def _identical_dense(net, rates, net_rows, rates_rows) -> jax.Array:
    """`identical` by comparing every classifier with every row, in one pass over the
    population (Q rows cost about what one does: reading the population bounds it)."""

    def same(a, r):
        eq = a[:, None] == r[None]
        return jnp.all(eq.reshape(eq.shape[:2] + (-1,)), axis=2)

    return _all_leaves(same, net, rates, net_rows, rates_rows)


def _all_leaves(same, net, rates, net_rows, rates_rows) -> jax.Array:
    """`same(a, r)` of every network leaf (and the rates, if given) against its rows, and-ed."""
    pairs = list(zip(jax.tree.leaves(net), jax.tree.leaves(net_rows), strict=True))
    if rates is not None:
        pairs.append((rates, rates_rows))
    eq = None
    for a, r in pairs:
        eq = same(a, r) if eq is None else eq & same(a, r)
    return eq


def cover(
    pop: Population,
    key: jax.Array,
    x: jax.Array,
    match: jax.Array,
    act: jax.Array,
    t: jax.Array,
    table: jax.Array,
    n_actions: int,
    config: XCSFConfig,
    active: jax.Array | bool = True,
) -> tuple[Population, jax.Array, jax.Array, jax.Array, jax.Array]:
    """Covering (SPEC 1.3): for each action without an advocate in [M], generate random networks in
    batches of `cover_batch` until one matches x and advocates it; insert it into [P] and [M], then
    delete while sum(num) > N. Nothing happens where `active` is False (a TCS step that keeps its
    [A]). Returns (pop, match, act, failed, born): failed is True if `cover_max_tries` candidates
    did not fill every action; born [C] marks the slots written (a slot freed by deletion and
    reused holds a new classifier, so masks of older sets must drop it)."""
    n_inputs = x.shape[-1]
    batch = config.cover_batch
    max_rounds = max(1, -(-config.cover_max_tries // batch))
    f32 = pop.error.dtype

    def missing(match, act, alive):
        adv = (act[:, None] == jnp.arange(n_actions)) & (match & alive)[:, None]
        return ~jnp.any(adv, axis=0)

    active = jnp.asarray(active)

    def cond(carry):
        p, m, a, _, _, rounds = carry
        return active & jnp.any(missing(m, a, p.alive)) & (rounds < max_rounds)

    def body(carry):
        p, m, a, born, k, rounds = carry
        k, k_net, k_del = jax.random.split(k, 3)
        cand, cand_rates = random_networks(k_net, batch, config, n_inputs)
        c_match, c_act = match_and_act(cand, jnp.ones((batch,), bool), x, table, config)
        need = missing(m, a, p.alive)
        goods = [c_match & (c_act == action) for action in range(n_actions)]
        winners = jnp.stack([jnp.argmax(good) for good in goods])
        if p.cache is not None:  # the evaluation caches of each action's candidate
            caches = cache_rows(jax.tree.map(lambda leaf: leaf[winners], cand), config, n_inputs)
        for action in range(n_actions):
            good = goods[action]
            ok = need[action] & jnp.any(good)
            j = winners[action]
            slot = jnp.where(ok, first_free(p.alive), p.capacity)
            row = jax.tree.map(lambda leaf, j=j: leaf[j], cand)
            p = write_row(
                p,
                slot,
                row,
                cand_rates[j],
                jnp.zeros(p.pred_w.shape[-1], f32),
                jnp.asarray(config.error_init, f32),
                jnp.asarray(config.fitness_init, f32),
                jnp.asarray(1.0, f32),
                t,
                cache_row=None if p.cache is None else {k: v[action] for k, v in caches.items()},
            )
            m = m.at[slot].set(True, mode="drop")
            a = a.at[slot].set(action, mode="drop")
            born = born.at[slot].set(True, mode="drop")
        p = delete_until_full(p, k_del, config.N, config)
        return p, m & p.alive, a, born, k, rounds + 1

    born = jnp.zeros_like(pop.alive)
    pop, match, act, born, _, _ = jax.lax.while_loop(cond, body, (pop, match, act, born, key, 0))
    failed = active & jnp.any(missing(match, act, pop.alive))
    return pop, match, act, failed, born & pop.alive


# --------------------------------------------------------------------------------------------
# The per-step kernel


@struct.dataclass
class SeedState:
    """One seed's learner and environment state, carried between steps (device side).

    prev_mask: [C] the previous action set [A]-1; prev_x: [I] its state; prev_r: its reward.
    mode: trial type (EXPLORE, EXPLOIT, PROBE); trial_steps: moves in the current trial;
    trial_opt: optimal moves from the trial's start (-1 where the env has no optimum).
    t: the GA clock, one tick per reinforcement event (SPEC 1.12).

    TCS only (SPEC §4; unused and constant otherwise): aset [C] the action set in control;
    set_x [I] the state s_A where its [M] formed; chain: whether a set is in control; action: its
    action; t_i: steps since its [M] formed; formations: [M] formations in this trial;
    end_set: the environment ended the set (a Khepera bump); mem: the networks' evaluation state
    (SNN membranes, None for the MLP), reset at trial start and carried between steps (SPEC 2.7).
    """

    pop: Population
    env_state: object
    obs: jax.Array
    key: jax.Array
    mode: jax.Array
    trial_steps: jax.Array
    trial_opt: jax.Array
    prev_mask: jax.Array
    prev_x: jax.Array
    prev_r: jax.Array
    has_prev: jax.Array
    t: jax.Array
    aset: jax.Array
    set_x: jax.Array
    chain: jax.Array
    action: jax.Array
    t_i: jax.Array
    formations: jax.Array
    end_set: jax.Array
    mem: object = None


@struct.dataclass
class StepOut:
    """What the host needs after a step, all small: per seed scalars and index pairs.

    ga: [2] whether the GA runs on the two sets reinforced this step ([A]-1 and [A]; under TCS the
    dropped set D and the set at the goal); parents: [2, 2] their parent indices.
    formations: [M] formations so far in the trial (1 per step without TCS).
    reason: TCS only, how the set in control was resolved (`jaxlcs.tcs.REASONS`), -1 when a set
    formed without one in control (trial start); switched: TCS only, a continuing set changed its
    action (SPEC 4.8).
    """

    done: jax.Array
    goal: jax.Array
    mode: jax.Array
    steps: jax.Array
    opt: jax.Array
    ga: jax.Array
    parents: jax.Array
    cover_failed: jax.Array
    formations: jax.Array
    reason: jax.Array
    switched: jax.Array


def _rows(mask: jax.Array, a: jax.Array) -> jax.Array:
    """A [C] mask shaped to broadcast against a [C, ...] array."""
    return mask.reshape(mask.shape + (1,) * (a.ndim - mask.ndim))


class Kernels:
    """The jittable per-seed functions of one (environment, config) pair.

    `env` follows envs' gymnax contract; probes use `env.reset_probe` and `env.optimal_steps`
    when `probes` is True (SPEC 1.1). `config.tcs` switches the step between the multistep XCS
    loop (SPEC 1.8) and the TCS loop (SPEC §4); everything else is shared.
    """

    def __init__(self, env, env_params, config: XCSFConfig, probes: bool):
        self.env = env
        self.env_params = env_params
        self.config = config
        self.probes = probes and hasattr(env, "reset_probe")
        self.table = decode_table(env)
        self.n_actions = env.num_actions
        self.n_inputs = env.obs_size

    def next_mode(self, mode: jax.Array) -> jax.Array:
        if self.probes:
            return (mode + 1) % 3
        return (mode + 1) % 2

    def _reset(self, key: jax.Array, mode: jax.Array):
        obs, state = self.env.reset(key, self.env_params)
        if self.probes:
            p_obs, p_state = self.env.reset_probe(key, self.env_params)
            is_probe = mode == PROBE
            obs = jnp.where(is_probe, p_obs, obs)
            state = jax.tree.map(lambda a, b: jnp.where(is_probe, a, b), p_state, state)
        if hasattr(self.env, "trial_optimum"):
            opt = jnp.asarray(self.env.trial_optimum(state, self.env_params), jnp.int32)
        else:
            opt = jnp.asarray(-1, jnp.int32)
        return obs, state, opt

    def fresh_mem(self, capacity: int):
        """Evaluation state of a population at trial start (SPEC 2.7); None for the MLP."""
        return networks.initial_state(self.config.net, capacity, self.n_inputs, self.config)

    def evaluation_mem(self, s: SeedState):
        """The membranes a TCS step evaluates the new state from: those carried since trial
        start (SPEC 2.7), or fresh ones under the `tcs_membranes="reset"` ablation."""
        if self.config.tcs_membranes == "persist":
            return s.mem
        return self.fresh_mem(s.pop.capacity)

    def init(self, key: jax.Array, pop: Population) -> SeedState:
        """A seed's state at the start of its first (explore) trial."""
        key, k_reset = jax.random.split(key)
        c = pop.capacity
        zero = jnp.asarray(0, jnp.int32)
        no_x = jnp.zeros((self.n_inputs,), jnp.float32)  # envs observe float32 [I]
        s = SeedState(
            pop=pop,
            env_state=None,  # set by start_trial, as every per-trial field below
            obs=no_x,
            key=key,
            mode=zero,
            trial_steps=zero,
            trial_opt=zero,
            prev_mask=jnp.zeros((c,), bool),
            prev_x=no_x,
            prev_r=jnp.asarray(0.0, jnp.float32),
            has_prev=jnp.asarray(False),
            t=jnp.asarray(0.0, jnp.float32),
            aset=jnp.zeros((c,), bool),
            set_x=no_x,
            chain=jnp.asarray(False),
            action=zero,
            t_i=zero,
            formations=zero,
            end_set=jnp.asarray(False),
        )
        return self.start_trial(s, k_reset, EXPLORE)

    def start_trial(self, s: SeedState, key: jax.Array, mode: int | jax.Array) -> SeedState:
        """`s` at the start of a fresh trial of `mode`: the env reset (probe start for PROBE),
        no set carried, trial counters at 0, fresh membranes (SPEC 2.7, 4.1). The population, key
        and GA clock are kept. The step kernels end a trial through `_end_trial`, which uses it."""
        mode = jnp.asarray(mode, jnp.int32)
        obs, env_state, opt = self._reset(key, mode)
        c = s.pop.capacity
        zero = jnp.asarray(0, jnp.int32)
        no_set = jnp.zeros((c,), bool)
        return s.replace(
            env_state=env_state,
            obs=obs,
            mode=mode,
            trial_steps=zero,
            trial_opt=opt,
            prev_mask=no_set,
            has_prev=jnp.asarray(False),
            aset=no_set,
            chain=jnp.asarray(False),
            t_i=zero,
            formations=zero,
            end_set=jnp.asarray(False),
            mem=self.fresh_mem(c) if self.config.tcs else None,
        )

    def refresh_mem(self, mem, rows: jax.Array):
        """Fresh membranes (SPEC 2.7) for the classifiers where rows [C] is True."""
        if mem is None:
            return None
        fresh = self.fresh_mem(rows.shape[0])
        return jax.tree.map(lambda f, m: jnp.where(_rows(rows, m), f, m), fresh, mem)

    def forget_born(self, s: SeedState, born: jax.Array) -> SeedState:
        """Drop slots that now hold a new classifier from the carried sets, and give them fresh
        membranes (a newborn has not been evaluated yet, SPEC 2.7)."""
        alive = s.pop.alive & ~born
        return s.replace(
            prev_mask=s.prev_mask & alive,
            aset=s.aset & alive,
            mem=self.refresh_mem(s.mem, born),
        )

    def _env_step(self, s: SeedState, key: jax.Array, action: jax.Array):
        obs2, env_state2, reward, done, info = self.env.step(
            key, s.env_state, action, self.env_params
        )
        goal = done & ~info["truncated"]
        end_set = jnp.asarray(info.get("bump", False))
        return obs2, env_state2, reward.astype(jnp.float32), done, goal, end_set

    def _end_trial(self, s: SeedState, done: jax.Array, key: jax.Array) -> SeedState:
        """`s` (the state after a step) where the trial goes on; where it ended (`done`), the
        start of the next trial (`start_trial` in the next mode, from `key`)."""
        fresh = self.start_trial(s, key, self.next_mode(s.mode))
        # Fields a fresh trial keeps (the population, key, GA clock) are the same arrays: no select.
        return jax.tree.map(lambda a, b: b if a is b else jnp.where(done, a, b), fresh, s)

    def _reinforce(self, pop, in_set, x, payoff, do, t, explore, key):
        """Update a set if `do`, tick the GA clock (on explore updates only under
        config.ga_clock "explore") and decide the GA (explore only, SPEC 1.12, 1.18). Returns
        (pop, t, ga, draw): draw = (key, fitness, in_set), what `parents_of` picks the parents
        from."""
        cfg = self.config
        pop = update_set(pop, in_set & do, x, payoff, cfg)
        tick = do if cfg.ga_clock == "all" else do & explore
        t = t + tick.astype(t.dtype)
        ga = do & explore & ga_due(pop, in_set, t, cfg.theta_ga)
        pop = pop.replace(ts=jnp.where(in_set & ga, t, pop.ts))
        return pop, t, ga, (key, pop.fitness, in_set)

    @staticmethod
    def parents_of(draws) -> jax.Array:
        """The GA parents [2, 2] of a step's two sets from its `draws` (keys [2, ...], fitness
        [2, C], sets [2, C]): `select_parents` of each, a fitness roulette over the population."""
        keys, fitness, sets = draws
        return jax.vmap(select_parents)(keys, fitness, sets)

    def step(self, s: SeedState) -> tuple[SeedState, StepOut]:
        """One environment step: the TCS loop if `config.tcs`, else the multistep XCS loop."""
        new, out, draws = self.step_deferred(s)
        return new, out.replace(parents=self.parents_of(draws))

    def step_deferred(self, s: SeedState) -> tuple[SeedState, StepOut, tuple]:
        """`step` without picking the GA parents: out.parents is zeros, and `parents_of(draws)`
        gives `step`'s. The roulettes cost two passes over the population per step, and only
        the last step of a device loop (where a GA fires) needs them (`Run.advance`)."""
        return self._step_tcs(s) if self.config.tcs else self._step_xcs(s)

    def _step_xcs(self, s: SeedState) -> tuple[SeedState, StepOut, tuple]:
        """One environment step of the multistep loop in [BW]'s order (SPEC 1.8).

        Form [M] (covering as needed), choose the action, form [A]; update [A]-1 with
        r + gamma max PA; act; at the goal update [A] with r. The GA's triggers and parents are
        returned for the host; the GA itself runs there after this step.
        """
        cfg = self.config
        key, k_cover, k_act, k_env, k_reset, k_p1, k_p2 = jax.random.split(s.key, 7)
        pop = s.pop
        x = s.obs
        match, act = population_read_out(pop, x, cfg, self.table)
        pop, match, act, cover_failed, born = cover(
            pop, k_cover, x, match, act, s.t, self.table, self.n_actions, cfg
        )
        prev_mask = s.prev_mask & pop.alive & ~born
        p = predict(pop.pred_w, x, cfg.x0)
        pa, present = prediction_array(p, pop.fitness, match, act, self.n_actions)
        explore = s.mode == EXPLORE
        learn = s.mode != PROBE
        action = choose_action(k_act, pa, present, explore, cfg.explore_selection)
        aset = match & (act == action)

        # [A]-1 gets r-1 + gamma max PA (SPEC 1.8 step 2); probes never learn (SPEC 1.1).
        do_prev = s.has_prev & learn & jnp.any(prev_mask)
        payoff = s.prev_r + cfg.gamma * max_prediction(pa, present)
        pop, t, ga_prev, draw_prev = self._reinforce(
            pop, prev_mask, s.prev_x, payoff, do_prev, s.t, explore, k_p1
        )

        obs2, env_state2, reward, done, goal, _ = self._env_step(s, k_env, action)
        # At the goal [A] gets P = r (SPEC 1.8 step 3).
        pop, t, ga_final, draw_final = self._reinforce(
            pop, aset, x, reward, goal & learn, t, explore, k_p2
        )

        steps = s.trial_steps + 1
        new = s.replace(
            pop=pop,
            env_state=env_state2,
            obs=obs2,
            key=key,
            trial_steps=steps,
            prev_mask=aset,
            prev_x=x,
            prev_r=reward,
            has_prev=jnp.asarray(True),
            t=t,
        )
        new = self._end_trial(new, done, k_reset)
        out = StepOut(
            done=done,
            goal=goal,
            mode=s.mode,
            steps=steps,
            opt=s.trial_opt,
            ga=jnp.stack([ga_prev, ga_final]),
            parents=jnp.zeros((2, 2), jnp.int32),  # `step` fills them in from the draws
            cover_failed=cover_failed,
            formations=steps,  # without TCS every step forms [M]
            reason=jnp.asarray(-1, jnp.int32),
            switched=jnp.asarray(False),
        )
        return new, out, _stack_draws(draw_prev, draw_final)

    def _evaluate_tcs(self, s: SeedState, aset: jax.Array, x: jax.Array, p: jax.Array, key):
        """The evaluation of a TCS step and the resolution of the set in control (SPEC 4.5-4.7).

        Returns (high [C, 3], resolution, membranes). Only evaluated networks advance: everyone
        when a new [M] forms (no set in control, or it drops), else the members of [A]. The
        spiking nets evaluate those members first (`evaluate_rows`), which is all the resolution
        needs, and everyone only where [M] forms (`evaluate_if`): the same values at a fraction
        of the LIF rollouts. The MLP evaluates everyone at once; its forward pass is cheap enough
        that the members-first bookkeeping made it slower (1.13x at N = 1000)."""
        cfg = self.config
        pop = s.pop
        mem0 = self.evaluation_mem(s)

        def resolve(high):
            match = aset & networks.matches(high)
            weight = pop.fitness * p
            return tcs.resolve(key, aset, match, weight, s.t_i, cfg.timeout, force=s.end_set)

        if cfg.net != "snn":
            # Stateless: no membranes to carry, so the non-TCS evaluation serves.
            high, mem_new = population_high(pop, x, cfg), mem0
            res = resolve(high)
            evaluated = ~s.chain | res.drop | aset  # [M] forms (everyone), else [A]'s members
            mem = jax.tree.map(lambda n, o: jnp.where(_rows(evaluated, n), n, o), mem_new, s.mem)
            return high, res, mem
        high_a, mem_a = evaluate_rows(pop.net, x, mem0, aset, cfg)
        res = resolve(high_a)
        form = ~s.chain | res.drop
        high_m, mem_m = evaluate_if(form, pop.net, x, mem0, cfg)

        def pick(m, a, o):
            return jnp.where(form, m, jnp.where(_rows(aset, a), a, o))

        return jnp.where(form, high_m, high_a), res, jax.tree.map(pick, mem_m, mem_a, s.mem)

    def _step_tcs(self, s: SeedState) -> tuple[SeedState, StepOut, tuple]:
        """One environment step of the TCS loop (SPEC §4).

        The new state is evaluated from `evaluation_mem` (the membranes carried since trial
        start; `_evaluate_tcs`). If a set is in control it is resolved (`tcs.resolve`):
        continuing, it re-selects its action among its members (`tcs.reselect`); dropping, a new
        [M] forms here (covering as needed), its maxPA pays the dropped set e^(-rho t_i) maxPA
        at that set's s_A, and a new [A] takes control. Only the members of a continuing set
        advance their membranes; forming [M] evaluates (and advances) everyone. At the goal the
        set in control gets e^(-phi t_t) r at its s_A. The GA runs, on the host, on both
        reinforced sets when exploring.
        """
        cfg = self.config
        keys = jax.random.split(s.key, 9)
        key, k_res, k_sel, k_cover, k_act, k_env, k_reset, k_p1, k_p2 = keys
        pop = s.pop
        x = s.obs
        explore = s.mode == EXPLORE
        learn = s.mode != PROBE

        aset = s.aset & pop.alive
        p = predict(pop.pred_w, x, cfg.x0)
        high, res, mem = self._evaluate_tcs(s, aset, x, p, k_res)
        form = ~s.chain | res.drop
        dropped = res.dropped & s.chain
        match = pop.alive & networks.matches(high)
        act = self.table[networks.decode(high)]

        # A new [M] where the set dropped (or none is in control): cover, PA, choose, [A].
        pop, match, act, cover_failed, born = cover(
            pop, k_cover, x, match, act, s.t, self.table, self.n_actions, cfg, active=form
        )
        dropped = dropped & pop.alive & ~born
        p = predict(pop.pred_w, x, cfg.x0)
        pa, present = prediction_array(p, pop.fitness, match, act, self.n_actions)
        m_action = choose_action(k_act, pa, present, explore)
        m_set = match & (act == m_action)
        # A continuing set re-selects its action among its members.
        keep = res.keep & pop.alive & ~born
        c_action, c_set = tcs.reselect(
            k_sel, keep, act, p, pop.fitness, self.n_actions, explore, cfg.tcs_reselection
        )
        action = jnp.where(form, m_action, c_action)
        in_control = jnp.where(form, m_set, c_set)
        set_x = jnp.where(form, x, s.set_x)

        # The dropped set: e^(-rho t_i) maxPA of the new [M], predictions at its s_A (SPEC 4.3, 4.9)
        do_drop = form & learn & jnp.any(dropped)
        payoff_d = tcs.drop_payoff(max_prediction(pa, present), s.t_i, cfg.rho)
        pop, t, ga_drop, draw_drop = self._reinforce(
            pop, dropped, s.set_x, payoff_d, do_drop, s.t, explore, k_p1
        )

        obs2, env_state2, reward, done, goal, end_set = self._env_step(s, k_env, action)
        steps = s.trial_steps + 1
        formations = s.formations + form.astype(jnp.int32)
        t_i = jnp.where(form, 0, s.t_i) + 1
        t_t = formations if cfg.tcs_time_base == "formations" else steps
        # At the goal the set in control gets e^(-phi t_t) r at its s_A (SPEC 4.4).
        payoff_g = tcs.goal_payoff(reward, t_t, cfg.phi)
        pop, t, ga_goal, draw_goal = self._reinforce(
            pop, in_control, set_x, payoff_g, goal & learn, t, explore, k_p2
        )

        # Newborns start with fresh membranes; at trial end everyone does (SPEC 4.1).
        new = s.replace(
            pop=pop,
            env_state=env_state2,
            obs=obs2,
            key=key,
            trial_steps=steps,
            t=t,
            aset=in_control,
            set_x=set_x,
            chain=jnp.asarray(True),
            action=action,
            t_i=t_i,
            formations=formations,
            end_set=end_set,
            mem=self.refresh_mem(mem, born),
        )
        new = self._end_trial(new, done, k_reset)
        out = StepOut(
            ga=jnp.stack([ga_drop, ga_goal]),
            parents=jnp.zeros((2, 2), jnp.int32),  # `step` fills them in from the draws
            formations=formations,
            reason=jnp.where(s.chain, res.reason, -1),
            switched=s.chain & ~res.drop & (c_action != s.action),
            done=done,
            goal=goal,
            mode=s.mode,
            steps=steps,
            opt=s.trial_opt,
            cover_failed=cover_failed,
        )
        return new, out, _stack_draws(draw_drop, draw_goal)


def insert_offspring(
    pop: Population,
    key: jax.Array,
    net_rows: Networks,
    rates_rows: jax.Array,
    pred_w_rows: jax.Array,
    params: jax.Array,
    valid: jax.Array,
    config: XCSFConfig,
    merge_rates: bool,
) -> tuple[Population, jax.Array]:
    """Insert GA offspring for one seed (SPEC 1.14-1.16, 3.6), in events of two.

    net_rows etc.: [E, 2, ...] offspring of E GA events; params: [E, 2, 4] (error, fitness, as, ts);
    valid: [E, 2]. An offspring whose network equals an alive classifier's increments that
    classifier's numerosity; otherwise it takes a free slot. After each event's pair, delete
    while sum(num) > N. Returns (pop, born) with born [C] the slots that now hold a new classifier.
    """
    pop, born, slots = insert_offspring_rows(
        pop, key, net_rows, rates_rows, pred_w_rows, params, valid, config, merge_rates
    )
    # insert_offspring_rows has written their hashes (whash) already.
    n_inputs = pop.pred_w.shape[-1] - 1
    cache = write_cache(pop.cache, slots, net_rows, config, n_inputs)
    net = write_networks(pop.net, slots, net_rows)
    return pop.replace(net=net, whash=pop.whash, cache=cache), born


def write_networks(
    net: Networks, slots: jax.Array, net_rows: Networks, seed: jax.Array | None = None
) -> Networks:
    """`net` with offspring q's network (net_rows [E, 2, ...] as `insert_offspring` takes them,
    q = 2e + j) written to slot slots[q], q in order (a later write to a slot wins); a slot >=
    capacity writes nothing. With `seed`, `net` has a leading seed axis and the rows go to that
    seed's slots, in place (`Run._insert_at`)."""
    return _write_rows(net, slots, _offspring_rows(net_rows), seed)


def _offspring_rows(net_rows: Networks) -> Networks:
    """Offspring networks [E, 2, ...] as one row per offspring [2E, ...], q = 2e + j."""
    return jax.tree.map(lambda a: a.reshape((-1,) + a.shape[2:]), net_rows)


def _write_rows(tree, slots: jax.Array, rows, seed: jax.Array | None = None):
    """`tree` (leaves [C, ...], or [S, C, ...] with `seed`) with row q of `rows` written to slot
    slots[q], q in order (a later write to a slot wins); a slot >= capacity writes nothing."""
    for q in range(slots.shape[0]):
        at = slots[q] if seed is None else (seed, slots[q])
        tree = jax.tree.map(lambda a, r, q=q, at=at: a.at[at].set(r[q], mode="drop"), tree, rows)
    return tree


def insert_offspring_rows(
    pop: Population,
    key: jax.Array,
    net_rows: Networks,
    rates_rows: jax.Array,
    pred_w_rows: jax.Array,
    params: jax.Array,
    valid: jax.Array,
    config: XCSFConfig,
    merge_rates: bool,
    nets_at: tuple[Networks, jax.Array] | None = None,
) -> tuple[Population, jax.Array, jax.Array]:
    """`insert_offspring` except that the networks are not written: returns (pop with its old
    `net`, born, slots [2E]: where each offspring's network goes, in order, capacity for none),
    for `write_networks`. Nothing here reads a network written during the call, so writing them
    afterwards gives `insert_offspring`'s result; a caller holding the networks elsewhere (one
    seed's rows of a batched population) writes them there without copying them.

    nets_at: (seed-batched Networks, seed index) where `pop` is that seed's slice without its
    networks (`pop.net` None, `Run._insert_at`): they are read there, not sliced out."""
    n_events = valid.shape[0]
    flat = jax.tree.map(lambda a: a.reshape((2 * n_events,) + a.shape[2:]), net_rows)
    flat_rates = rates_rows.reshape(2 * n_events, -1) if merge_rates else None
    # Equality with the population as it was and among the offspring, computed once. A slot
    # written during this call holds offspring src[c], so its equality is that offspring's.
    nets, seed = (pop.net, None) if nets_at is None else nets_at
    eq_pop = identical(
        nets,
        pop.rates if merge_rates else None,
        flat,
        flat_rates,
        rows=pop.alive,
        hashes=pop.whash,
        seed=seed,
    )
    flat_hash = weights_hash(flat.weights)
    eq_off = identical(flat, flat_rates, flat, flat_rates)
    src = jnp.full(pop.alive.shape, -1, jnp.int32)
    born = jnp.zeros_like(pop.alive)
    slots = []
    cap = pop.capacity
    for e in range(n_events):
        for j in range(2):
            q = 2 * e + j
            rates = rates_rows[e, j]
            eq = pop.alive & jnp.where(src >= 0, eq_off[jnp.maximum(src, 0), q], eq_pop[:, q])
            same = jnp.where(jnp.any(eq), jnp.argmax(eq), -1).astype(jnp.int32)
            ok = valid[e, j]
            pop = pop.replace(
                num=pop.num.at[jnp.where(ok & (same >= 0), same, cap)].add(1, mode="drop")
            )
            slot = jnp.where(ok & (same < 0), first_free(pop.alive), cap)
            err, fit, as_size, ts = (params[e, j, k] for k in range(4))
            # The network is written by the caller (`write_networks`).
            pop = write_row(
                pop, slot, None, rates, pred_w_rows[e, j], err, fit, as_size, ts, flat_hash[q]
            )
            slots.append(slot)
            born = born.at[slot].set(True, mode="drop")
            src = src.at[slot].set(q, mode="drop")
        key, sub = jax.random.split(key)
        pop = delete_until_full(pop, sub, config.N, config)
    return pop, born & pop.alive, jnp.stack(slots).astype(jnp.int32)
