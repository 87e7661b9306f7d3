"""Benchmark: the engine with its seeds split over several CPU devices, beside one device.

    python -m experiments.bench.devices                  # SNN and MLP, N = 2000, S = 2, 4, 16
    python -m experiments.bench.devices --devices 2 --cases snn:2000:4 --rounds 6

XLA runs each call of a jitted kernel on one core. `Run(devices=D)` splits the S seeds over D
devices (`shard_map` over the seed axis), and on CPU each device is a core: this script starts
JAX with `--devices` CPU devices (default: every core; it sets `jax_num_cpu_devices` before
anything else touches JAX) and times, for each case, the same prefilled population
(`experiments.bench.engine.EngineCase`) on 1 device and on D, in alternating blocks so that load
from other processes hits both alike. Figures: env steps x seeds per second (median over
rounds), the median of the per-round ratios D / 1, and the step kernel's share of the time.
Results go to results/bench_devices/ with the machine, the load and the command.
"""

from __future__ import annotations

import argparse
import os
import sys
from datetime import UTC, datetime
from pathlib import Path

import jax
import numpy as np


def _parse(argv: list[str] | None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--devices", type=int, default=os.cpu_count(), help="CPU devices to split over")
    ap.add_argument(
        "--cases",
        nargs="+",
        default=[f"{net}:2000:{s}" for net in ("snn", "mlp") for s in (2, 4, 16)],
        help="net:N:S triples (S must be a multiple of --devices)",
    )
    ap.add_argument("--rounds", type=int, default=4)
    ap.add_argument("--block-s", type=float, default=1.5, dest="block_s")
    ap.add_argument("--out", default="results/bench_devices")
    args = ap.parse_args(argv)
    if args.devices < 2:
        raise ValueError(
            f"--devices must be >= 2 (the comparison is against 1), got {args.devices}"
        )
    if args.rounds < 1 or args.block_s <= 0:
        raise ValueError("--rounds must be >= 1 and --block-s > 0")
    cases = []
    for text in args.cases:
        parts = text.split(":")
        if (
            len(parts) != 3
            or parts[0] not in ("snn", "mlp")
            or not all(p.isdigit() for p in parts[1:])
        ):
            raise ValueError(f"--cases entries are net:N:S with net snn or mlp, got {text!r}")
        net, n, s = parts[0], int(parts[1]), int(parts[2])
        if s % args.devices:
            raise ValueError(f"case {text}: S = {s} is not a multiple of --devices {args.devices}")
        cases.append((net, n, s))
    args.cases = cases
    return args


def main(argv: list[str] | None = None) -> dict:
    args = _parse(argv)
    jax.config.update("jax_num_cpu_devices", args.devices)  # before any JAX operation
    from experiments.bench.engine import EngineCase, run_rounds
    from experiments.common import format_table, machine_info, write_json

    load_before = os.getloadavg()
    pairs = []
    for net, n, s in args.cases:
        pair = (EngineCase(net, n, s), EngineCase(net, n, s, devices=args.devices))
        for case in pair:
            print(f"warming up {case.name} ...", flush=True)
            case.warm_up(10)
        pairs.append(pair)
    loads = run_rounds([c for p in pairs for c in p], args.rounds, args.block_s)

    rows, results = [], []
    for one, many in pairs:
        a, b = one.summary(), many.summary()
        ratio = float(
            np.median(
                [
                    (y["env_steps"] / y["wall_s"]) / (x["env_steps"] / x["wall_s"])
                    for x, y in zip(one.blocks, many.blocks, strict=True)
                ]
            )
        )
        results.append({"one_device": a, "devices": b, "ratio": ratio})
        rows.append(
            [
                f"{one.net} N={one.n} S={one.n_seeds}",
                f"{a['env_steps_per_s']:.0f}",
                f"{b['env_steps_per_s']:.0f}",
                f"{ratio:.2f}",
                f"{100 * (1 - a['host_share']):.0f}% / {100 * (1 - b['host_share']):.0f}%",
            ]
        )
    command = " ".join(
        ["python -m experiments.bench.devices", *(sys.argv[1:] if argv is None else argv)]
    )
    header = [
        "case",
        "steps/s, 1 device",
        f"steps/s, {args.devices} devices",
        "ratio",
        "step kernel share (1 / D)",
    ]
    print(format_table(header, rows))
    result = {
        "command": command,
        "machine": machine_info(),
        "devices": args.devices,
        "load_average_before": load_before,
        "load_average_per_round": loads,
        "cases": results,
    }
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"bench_{datetime.now(UTC):%Y%m%dT%H%M%SZ}.json"
    write_json(path, result)
    print(f"saved {path}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
