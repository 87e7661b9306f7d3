"""Benchmark of the network kernels (jaxlcs.snn, jaxlcs.mlp): one evaluation of a population.

    python -m experiments.bench.kernels            # all variants, 30 timed rounds
    python -m experiments.bench.kernels --quick    # the default kernels, old and new, 10 rounds
    python -m experiments.bench.kernels --quick --profile  # and where its time goes

Populations as in the paper's grid runs: I = 2 inputs, H = 16 padded hidden neurons of which 1-5
are alive (random subset), O = 3 outputs, every live legal link enabled. Sizes: C = 20000 and
C = 2000 for one seed, and S = 16 seeds x C = 2000 through `jax.vmap`. Each figure is the median
(and min) over rounds of one call's wall time after warm-up, with `block_until_ready`; the variants
are timed in interleaved rounds so that load from other processes hits them alike. The previous
population kernel (`_previous_evaluate`, classifier-last blocks of 32) runs beside the current one
at every size, and the ratios of their medians close the table. The native kernel
(`jaxlcs.native`, XCSFConfig.snn_kernel; equal results bit for bit, checked before timing) runs
beside them on one thread and on XLA's CPU thread pool, where it builds. Alongside:
the machine, the load average, the floor set by reading the network tensors once (measured
streaming-read bandwidth) and the padded dense FLOPs. Results go to results/bench_kernels/.

`--profile` also runs the current kernel at C = 20000 under `jax.profiler` and prints the XLA
operations that take its time (self time per call, launches per call, share), from the trace's
per-operation events: a breakdown of the kernel, not a figure to compare across runs.
"""

from __future__ import annotations

import argparse
import collections
import glob
import gzip
import json
import os
import sys
import tempfile
import time
from collections.abc import Callable
from datetime import UTC, datetime
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import machine_info
from jaxlcs import mlp, native, snn
from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, Networks, random_networks
from jaxlcs.snn import SNNParams, SNNState

N_IN = 2
MAX_HIDDEN = 16
OUT_DIR = Path("results/bench_kernels")
PREVIOUS = "previous snn.evaluate (classifier-last blocks of 32)"
CURRENT = f"snn.evaluate (tiles of {snn.LANES}, chunk={snn.DEFAULT_CHUNK})"
NATIVE_1 = "native kernel (jaxlcs.native), 1 thread"
NATIVE_POOL = "native kernel (jaxlcs.native), XLA's thread pool"


def native_available() -> bool:
    """Whether the native LIF kernel builds here (if not, its rows are left out, with why)."""
    try:
        native.ensure()
    except native.NativeUnavailable as e:
        print(f"native kernel left out: {e}")
        return False
    return True


def population(key: jax.Array, n: int, kind: str) -> Networks:
    """n networks with 1-5 of the 16 hidden neurons alive (random subset), live links enabled."""
    cfg = XCSFConfig(net=kind, max_hidden=MAX_HIDDEN)
    net, _ = random_networks(key, n, cfg, N_IN, n_hidden=MAX_HIDDEN)
    k_count, k_perm = jax.random.split(jax.random.fold_in(key, 1))
    n_alive = jax.random.randint(k_count, (n, 1), 1, 6)
    rank = jnp.argsort(jax.random.uniform(k_perm, (n, MAX_HIDDEN)), axis=1)
    alive = rank < n_alive
    ones_in = jnp.ones((n, N_IN), bool)
    ones_out = jnp.ones((n, N_OUTPUTS), bool)
    target_ok = jnp.concatenate([alive, ones_out], axis=1)[:, :, None]
    source_ok = jnp.concatenate([ones_in, alive], axis=1)[:, None, :]
    enabled = net.enabled & target_ok & source_ok
    bias_alive = jnp.concatenate([alive, ones_out], axis=1)
    return Networks(
        weights=jnp.where(enabled, net.weights, 0.0),
        enabled=enabled,
        bias=jnp.where(bias_alive, net.bias, 0.0),
        node_alive=alive,
        node_sign=jnp.where(alive, net.node_sign, 1.0),
    )


def _previous_evaluate(
    net: Networks, x: jax.Array, state: SNNState, params: SNNParams, chunk: int = 32
) -> tuple[jax.Array, jax.Array, SNNState]:
    """The population kernel `snn.evaluate` replaced (kept as the baseline; same results bit for
    bit): blocks of `chunk` classifiers moved to ``[target, source, B]``, the small per-neuron
    arrays moved classifier-last once for the whole population, and no folding of a seed vmap."""
    n_classifiers, n_targets, n_sources = net.weights.shape
    n_hidden = net.node_alive.shape[-1]
    n_in = n_sources - n_hidden
    block = min(chunk, n_classifiers)
    gain_t = jnp.where(net.node_alive, net.node_sign, 0.0).T
    m_hid = state.membrane[:, n_in : n_in + n_hidden]
    m_hid = jnp.where(state.hidden_spikes & net.node_alive, snn._SPIKED, m_hid)
    packed_t = state.membrane.at[:, n_in : n_in + n_hidden].set(m_hid).T

    def matvec(w, s):  # w [T, K, B], s [K, B] -> [T, B], summed in source order
        return sum((w[:, k] * s[k] for k in range(1, s.shape[0])), w[:, 0] * s[0])

    def block_rollout(w_t, gain, packed):
        alive = gain != 0.0

        def output(p_out, p_hid):
            spikes = jnp.where(p_hid == snn._SPIKED, gain, 0.0)
            return snn._lif_packed(p_out, matvec(w_t[n_hidden:, n_in:], spikes), params)

        def body(carry, k):
            p_in, p_hid, p_out, counts = carry
            new_out = output(p_out, p_hid)
            p_out = jnp.where(k > 0, new_out, p_out)
            p_in = snn._lif_packed(p_in, x[:, None], params)
            current = matvec(w_t[:n_hidden, :n_in], (p_in == snn._SPIKED).astype(jnp.float32))
            current = current + matvec(
                w_t[:n_hidden, n_in:], jnp.where(p_hid == snn._SPIKED, gain, 0.0)
            )
            p_hid = snn._lif_packed(p_hid, current, params, alive)
            return (p_in, p_hid, p_out, counts + ((new_out == snn._SPIKED) & (k > 0))), None

        parts = jnp.split(packed, [n_in, n_in + n_hidden])
        init = (*parts, jnp.zeros(parts[2].shape, jnp.int32))
        (p_in, p_hid, p_out, counts), _ = jax.lax.scan(body, init, jnp.arange(params.window))
        p_out = output(p_out, p_hid)
        return counts + (p_out == snn._SPIKED), jnp.concatenate([p_in, p_hid, p_out])

    def body(i, outs):
        start = jnp.minimum(i * block, n_classifiers - block)
        weights, enabled = (
            jax.lax.dynamic_slice_in_dim(a, start, block, 0) for a in (net.weights, net.enabled)
        )
        w_t = jnp.where(enabled, weights, 0.0).reshape(block, n_targets * n_sources).T
        gain, packed = (
            jax.lax.dynamic_slice_in_dim(a, start, block, 1) for a in (gain_t, packed_t)
        )
        res = block_rollout(w_t.reshape(n_targets, n_sources, block), gain, packed)
        return tuple(
            jax.lax.dynamic_update_slice_in_dim(o, r, start, 1)
            for o, r in zip(outs, res, strict=True)
        )

    init = (jnp.zeros((N_OUTPUTS, n_classifiers), jnp.int32), packed_t)
    counts_t, packed_t = jax.lax.fori_loop(0, -(-n_classifiers // block), body, init)
    counts, packed = counts_t.T, packed_t.T
    new = SNNState(
        membrane=jnp.where(packed == snn._SPIKED, params.c, packed),
        hidden_spikes=packed[:, n_in : n_in + n_hidden] == snn._SPIKED,
    )
    return counts >= params.high_spikes, counts, new


def machine() -> dict:
    """`experiments.common.machine_info` plus what bears on kernel timings."""
    return {
        **machine_info(),
        "cpus_usable": len(os.sched_getaffinity(0)),
        "devices": [str(d) for d in jax.devices()],
        "xla_flags": os.environ.get("XLA_FLAGS", ""),
    }


def warm(cases: list[dict]) -> None:
    """First call (compilation included) and a second warm-up call of every case."""
    for case in cases:
        t0 = time.perf_counter()
        case["out"] = jax.block_until_ready(case["fn"](*case["args"]))
        case["first_call_s"] = time.perf_counter() - t0
        jax.block_until_ready(case["fn"](*case["args"]))


def timed_rounds(cases: list[dict], rounds: int) -> None:
    """Time one call of every case per round, the cases interleaved. Wall time, and the process's
    CPU time (all threads), which other processes' load does not inflate."""
    for case in cases:
        case["times"], case["cpu"] = [], []
    for _ in range(rounds):
        for case in cases:
            c0, t0 = time.process_time(), time.perf_counter()
            jax.block_until_ready(case["fn"](*case["args"]))
            case["times"].append(time.perf_counter() - t0)
            case["cpu"].append(time.process_time() - c0)


def stack(tree, n: int):
    return jax.tree.map(lambda a: jnp.broadcast_to(a, (n,) + a.shape), tree)


def build_cases(quick: bool) -> tuple[list[dict], dict]:
    key = jax.random.PRNGKey(0)
    params = snn.SNNParams.from_config(XCSFConfig(snn_kernel="xla"))
    native_ok = native_available()
    x = jnp.array([0.3, 0.7], jnp.float32)
    cases: list[dict] = []
    inputs = {}

    def add(name: str, kind: str, c: int, s: int, fn: Callable, args: tuple) -> None:
        cases.append({"name": name, "kind": kind, "C": c, "S": s, "fn": jax.jit(fn), "args": args})

    for c in (20000, 2000):
        net_s, net_m = population(key, c, "snn"), population(key, c, "mlp")
        state = snn.initial_state(c, N_IN, MAX_HIDDEN, params.c_ini)
        inputs[c] = (net_s, x, state)
        snn_args = (net_s, x, state, params)
        add(PREVIOUS, "snn", c, 1, _previous_evaluate, snn_args)
        add(CURRENT, "snn", c, 1, snn.evaluate, snn_args)
        if native_ok:
            for threads, label in ((1, NATIVE_1), (0, NATIVE_POOL)):
                native_args = snn_args[:3] + (params.replace(native=True, threads=threads),)
                add(label, "snn", c, 1, snn.evaluate, native_args)
        chunks = () if quick else (32, 64, 256)
        for chunk in chunks:
            add(
                f"snn.evaluate chunk={chunk}",
                "snn",
                c,
                1,
                partial(snn.evaluate, chunk=chunk),
                snn_args,
            )
        if not quick:
            add(
                "snn.evaluate, sub-steps unrolled",
                "snn",
                c,
                1,
                partial(snn.evaluate, unroll=True),
                snn_args,
            )
            add(
                "snn.evaluate chunk=C (one block: classifier-last, no cache blocking)",
                "snn",
                c,
                1,
                partial(snn.evaluate, chunk=c),
                snn_args,
            )
            for unroll, label in ((1, "scan"), (True, "unrolled")):
                add(
                    f"vmap(snn.rollout) [batched dot_general 'cts,cs->ct'], {label}",
                    "snn",
                    c,
                    1,
                    jax.vmap(partial(snn.rollout, unroll=unroll), in_axes=(0, None, 0, None)),
                    snn_args,
                )
        add("mlp.evaluate", "mlp", c, 1, mlp.evaluate, (net_m, x))
        if c == 2000:
            n_seeds = 16
            xs = jnp.broadcast_to(x, (n_seeds, N_IN))
            seed_args = (stack(net_s, n_seeds), xs, stack(state, n_seeds), params)
            variants = [(PREVIOUS, _previous_evaluate, params), (CURRENT, snn.evaluate, params)]
            if native_ok:
                variants += [
                    (label, snn.evaluate, params.replace(native=True, threads=threads))
                    for threads, label in ((1, NATIVE_1), (0, NATIVE_POOL))
                ]
            for name, fn, p in variants:
                add(
                    f"vmap over seeds of {name}",
                    "snn",
                    c,
                    n_seeds,
                    jax.vmap(fn, in_axes=(0, 0, 0, None)),
                    seed_args[:3] + (p,),
                )
            add(
                "vmap over seeds of mlp.evaluate",
                "mlp",
                c,
                n_seeds,
                jax.vmap(mlp.evaluate),
                (stack(net_m, n_seeds), xs),
            )
    return cases, inputs


def floors(net: Networks, rounds: int) -> dict:
    """What one evaluation of C = 20000 cannot beat on this machine: reading the weights and the
    link mask once (timed as numpy's max over the weights plus a count of the mask, both
    bandwidth-bound), and the padded dense FLOPs."""
    weights = np.array(net.weights).reshape(-1)
    enabled = np.array(net.enabled)
    times = []
    for _ in range(3 * rounds):
        t0 = time.perf_counter()
        weights.max()
        np.count_nonzero(enabled)
        times.append(time.perf_counter() - t0)
    c = net.weights.shape[0]
    n_bytes = weights.nbytes + enabled.nbytes
    h = MAX_HIDDEN
    flops = 5 * c * 2 * (h * (N_IN + h) + N_OUTPUTS * h)  # 5 sub-steps of padded matvecs
    return {
        "network_bytes": int(n_bytes),
        "read_once_ms_median": 1e3 * float(np.median(times)),
        "read_once_ms_min": 1e3 * float(np.min(times)),
        "read_bandwidth_GBps_best": n_bytes / float(np.min(times)) / 1e9,
        "dense_padded_flops_per_rollout": flops,
    }


_RUNTIME_EVENTS = ("Execute", "PjitFunction", "PjRt", "block_until_ready")


def op_self_times(events: list[dict]) -> dict[str, tuple[float, int]]:
    """Self time (microseconds: its duration less that of the operations nested in it on the
    same thread) and count of every XLA operation in a Chrome/perfetto trace's complete ("X")
    events. Python frames ("$...") and the runtime's own events are not operations."""
    ops = [
        e
        for e in events
        if e.get("ph") == "X"
        and not e["name"].startswith("$")
        and not any(r in e["name"] for r in _RUNTIME_EVENTS)
    ]
    out: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0])
    by_thread = collections.defaultdict(list)
    for e in ops:
        by_thread[(e.get("pid"), e.get("tid"))].append(e)
    for evs in by_thread.values():
        evs.sort(key=lambda e: (float(e["ts"]), -float(e.get("dur", 0))))
        stack: list[list] = []  # [end, name, self time]
        for e in evs:
            start, dur = float(e["ts"]), float(e.get("dur", 0))
            while stack and stack[-1][0] <= start:
                _, name, own = stack.pop()
                out[name][0] += own
            if stack:
                stack[-1][2] -= dur  # nested in the enclosing operation
            stack.append([start + dur, e["name"], dur])
            out[e["name"]][1] += 1
        for _, name, own in stack:
            out[name][0] += own
    return {k: (v[0], int(v[1])) for k, v in out.items()}


def profile_ops(fn: Callable, args: tuple, calls: int = 10, top: int = 12) -> list[dict]:
    """Where the time of `fn(*args)` goes: `calls` warm calls traced by `jax.profiler`, the XLA
    operations' self times per call, largest first (the first `top`, then the rest summed)."""
    jax.block_until_ready(fn(*args))
    with tempfile.TemporaryDirectory() as d:
        with jax.profiler.trace(d, create_perfetto_trace=True):
            for _ in range(calls):
                jax.block_until_ready(fn(*args))
        (path,) = glob.glob(os.path.join(d, "**", "*.trace.json.gz"), recursive=True)
        with gzip.open(path) as f:
            trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    times = op_self_times(events)
    total = sum(t for t, _ in times.values()) or 1.0
    ranked = sorted(times.items(), key=lambda kv: -kv[1][0])

    def row(op: str, t: float, n: int) -> dict:
        return {
            "op": op,
            "ms_per_call": t / calls / 1e3,
            "launches_per_call": n / calls,
            "share": t / total,
        }

    rows = [row(k, t, n) for k, (t, n) in ranked[:top]]
    rest = ranked[top:]
    if rest:
        t, n = sum(v[0] for _, v in rest), sum(v[1] for _, v in rest)
        rows.append(row(f"({len(rest)} other operations)", t, n))
    return rows


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer variants and rounds")
    parser.add_argument("--rounds", type=int, default=None, help="timed rounds (default 30/10)")
    parser.add_argument(
        "--profile", action="store_true", help="print the current kernel's XLA operations"
    )
    args = parser.parse_args(argv)
    rounds = args.rounds or (10 if args.quick else 30)

    load_before = os.getloadavg()
    cases, inputs = build_cases(args.quick)
    warm(cases)
    # Every SNN variant of one size computes the same spike counts, and the population kernels
    # (current and previous) the same new state, bit for bit: check before timing.
    for c, (net, x, state) in inputs.items():
        want = snn.evaluate(net, x, state, snn.SNNParams.from_config(XCSFConfig(snn_kernel="xla")))
        for case in cases:
            if case["kind"] == "snn" and case["C"] == c and case["S"] == 1:
                got = case.pop("out")
                full = len(got) == 3  # a population kernel's (high, counts, state)
                pairs = zip(*(jax.tree.leaves(o if full else ()) for o in (got, want)), strict=True)
                assert np.array_equal(np.asarray(got[-2]), np.asarray(want[1])), case["name"]
                assert all(np.array_equal(a, b) for a, b in pairs), case["name"]
    timed_rounds(cases, rounds)
    floor = floors(inputs[20000][0], rounds)
    load_after = os.getloadavg()

    rows = []
    print(
        f"{'variant':72s} {'S':>3s} {'C':>6s} {'median ms':>10s} {'min ms':>8s} "
        f"{'cpu ms':>7s} {'1st s':>6s}"
    )
    for case in cases:
        row = {
            "name": case["name"],
            "S": case["S"],
            "C": case["C"],
            "median_ms": 1e3 * float(np.median(case["times"])),
            "min_ms": 1e3 * float(np.min(case["times"])),
            "cpu_ms_median": 1e3 * float(np.median(case["cpu"])),
            "first_call_s": case["first_call_s"],
        }
        rows.append(row)
        print(
            f"{row['name']:72s} {row['S']:3d} {row['C']:6d} {row['median_ms']:10.2f} "
            f"{row['min_ms']:8.2f} {row['cpu_ms_median']:7.2f} {row['first_call_s']:6.2f}"
        )
    ratios = {}
    for row in rows:
        for prefix in ("", "vmap over seeds of "):
            if row["name"] == prefix + CURRENT:
                old = next(r for r in rows if r["name"] == prefix + PREVIOUS and r["C"] == row["C"])
                key = f"S={row['S']} C={row['C']}"
                ratios[key] = row["median_ms"] / old["median_ms"]
                print(
                    f"{key}: previous {old['median_ms']:.2f} ms, current {row['median_ms']:.2f} "
                    f"ms (median), current/previous {ratios[key]:.2f}"
                )
    native_ratios = {}
    for row in rows:
        for prefix in ("", "vmap over seeds of "):
            for label in (NATIVE_1, NATIVE_POOL):
                if row["name"] == prefix + label:
                    name = prefix + CURRENT
                    xla = next(r for r in rows if r["name"] == name and r["C"] == row["C"])
                    key = f"S={row['S']} C={row['C']} {label}"
                    native_ratios[key] = row["median_ms"] / xla["median_ms"]
                    print(f"{key}: {row['median_ms']:.2f} ms, native/XLA {native_ratios[key]:.2f}")
    print(
        f"floor at C=20000: reading {floor['network_bytes'] / 1e6:.1f} MB of weights+mask once "
        f"takes {floor['read_once_ms_min']:.2f} ms at best ({floor['read_bandwidth_GBps_best']:.1f}"
        f" GB/s), median {floor['read_once_ms_median']:.2f} ms; "
        f"{floor['dense_padded_flops_per_rollout'] / 1e6:.0f} MFLOP of padded matvecs"
    )
    print(f"load average before {load_before}, after {load_after}")
    profile = None
    if args.profile:
        case = next(c for c in cases if c["name"] == CURRENT and c["C"] == 20000)
        profile = profile_ops(case["fn"], case["args"])
        print(f"{CURRENT}, C=20000, XLA operations by self time (jax.profiler, 10 calls):")
        for r in profile:
            print(
                f"  {r['op'][:60]:60s} {r['ms_per_call']:7.2f} ms/call "
                f"{r['launches_per_call']:7.0f} launches/call {100 * r['share']:5.1f}%"
            )

    result = {
        "command": " ".join(
            ["python -m experiments.bench.kernels", *(sys.argv[1:] if argv is None else argv)]
        ),
        "utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "load_average_before": load_before,
        "load_average_after": load_after,
        "rounds": rounds,
        "population": {"inputs": N_IN, "max_hidden": MAX_HIDDEN, "alive_hidden": "1-5"},
        "results": rows,
        "current_over_previous": ratios,
        "native_over_xla": native_ratios,
        "floor_C20000": floor,
        "profile_C20000": profile,
    }
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    path = OUT_DIR / f"bench_{datetime.now(UTC):%Y%m%dT%H%M%SZ}.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"saved {path}")
    return result


if __name__ == "__main__":
    main()
