"""Benchmark of the network kernels (jaxlcs.snn, jaxlcs.mlp): one evaluation of a population.

    python -m experiments.bench_kernels            # all variants, 30 timed rounds
    python -m experiments.bench_kernels --quick    # fewer variants and rounds

Populations as in the paper's grid runs: I = 2 inputs, H = 16 padded hidden neurons of which 1-5
are alive (random subset), O = 3 outputs, every live legal link enabled. Sizes: C = 20000 and
C = 2000 for one seed, and S = 16 seeds x C = 2000 through `jax.vmap`. Each figure is the median
(and min) over rounds of one call's wall time after warm-up, with `block_until_ready`; the variants
are timed in interleaved rounds so that load from other processes hits them alike. Alongside:
the machine, the load average, the floor set by reading the network tensors once (measured
streaming-read bandwidth) and the padded dense FLOPs. Results go to results/bench_kernels/.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Callable
from datetime import UTC, datetime
from functools import partial
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from experiments.common import machine_info
from jaxlcs import mlp, snn
from jaxlcs.config import XCSFConfig
from jaxlcs.population import N_OUTPUTS, Networks, random_networks

N_IN = 2
MAX_HIDDEN = 16
OUT_DIR = Path("results/bench_kernels")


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
    params = snn.SNNParams.from_config(XCSFConfig())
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
        chunks = (32,) if quick else (16, 32, 64, 256)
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
                "snn.evaluate chunk=32, sub-steps unrolled",
                "snn",
                c,
                1,
                partial(snn.evaluate, chunk=32, unroll=True),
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
            add(
                "vmap over seeds of snn.evaluate chunk=32",
                "snn",
                c,
                n_seeds,
                jax.vmap(partial(snn.evaluate, chunk=32), in_axes=(0, 0, 0, None)),
                (stack(net_s, n_seeds), xs, stack(state, n_seeds), params),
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


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer variants and rounds")
    parser.add_argument("--rounds", type=int, default=None, help="timed rounds (default 30/10)")
    args = parser.parse_args(argv)
    rounds = args.rounds or (10 if args.quick else 30)

    load_before = os.getloadavg()
    cases, inputs = build_cases(args.quick)
    warm(cases)
    # Every SNN variant of one size computes the same spike counts: check before timing.
    for c, (net, x, state) in inputs.items():
        want = snn.evaluate(net, x, state, snn.SNNParams.from_config(XCSFConfig()))[1]
        for case in cases:
            if case["kind"] == "snn" and case["C"] == c and case["S"] == 1:
                got = case.pop("out")
                got = got[1] if len(got) == 3 else got[0]
                assert np.array_equal(np.asarray(got), np.asarray(want)), case["name"]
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
    print(
        f"floor at C=20000: reading {floor['network_bytes'] / 1e6:.1f} MB of weights+mask once "
        f"takes {floor['read_once_ms_min']:.2f} ms at best ({floor['read_bandwidth_GBps_best']:.1f}"
        f" GB/s), median {floor['read_once_ms_median']:.2f} ms; "
        f"{floor['dense_padded_flops_per_rollout'] / 1e6:.0f} MFLOP of padded matvecs"
    )
    print(f"load average before {load_before}, after {load_after}")

    result = {
        "command": " ".join(
            ["python -m experiments.bench_kernels", *(sys.argv[1:] if argv is None else argv)]
        ),
        "utc": datetime.now(UTC).isoformat(timespec="seconds"),
        "machine": machine(),
        "load_average_before": load_before,
        "load_average_after": load_after,
        "rounds": rounds,
        "population": {"inputs": N_IN, "max_hidden": MAX_HIDDEN, "alive_hidden": "1-5"},
        "results": rows,
        "floor_C20000": floor,
    }
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    path = OUT_DIR / f"bench_{datetime.now(UTC):%Y%m%dT%H%M%SZ}.json"
    path.write_text(json.dumps(result, indent=2))
    print(f"saved {path}")
    return result


if __name__ == "__main__":
    main()
