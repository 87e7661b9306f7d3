"""Where a step's time goes: a jax.profiler trace of `Run.advance`, summed per XLA op.

    python -m experiments.bench.profile_step                    # SNN, N = 20000, one seed
    python -m experiments.bench.profile_step --net mlp --N 2000 --top 20
    python -m experiments.bench.profile_step --checkpoint results/paper/table1/snn/seed0.ckpt

The run is `experiments.bench.engine`'s (grid world, the population prefilled with N random
classifiers, no probes); after a warm-up it is traced for `--seconds` and every op the XLA:CPU
runtime executed is summed by name over the trace (its threads together): microseconds per env
step, calls per step, microseconds per call. Ops inside a loop are counted per round, and a
`while` op's time includes its body's ops, which are listed too. To see what an op computes,
dump the HLO (`XLA_FLAGS="--xla_dump_to=DIR --xla_dump_hlo_as_text"`) and look it up by name in
`*jit_advance*after_optimizations.txt`. The summary is written to `--out` as JSON.

With `--checkpoint` the run is a saved one (`Run.save`; a campaign's or a driver's checkpoint
that has trials left), continued where it stopped: the steady state of a real run (its trial
lengths, set sizes and GA rate), not the prefilled population. It learns and runs its GA as the
run would, on a copy (nothing is written back). The summary also gives the host's share: the
time in the GA (`Run._run_ga`, with its insert calls) and in recording ended trials.
"""

from __future__ import annotations

import argparse
import collections
import sys
import tempfile
import time
from pathlib import Path

import jax

from experiments.bench.engine import EngineCase, Timed
from experiments.common import machine_info, write_json
from jaxlcs.runner import Run


def op_totals(trace_dir: str) -> dict[str, tuple[int, int]]:
    """{op name: (total ns, calls)} over the XLA:CPU runtime threads of a trace."""
    from jax.profiler import ProfileData

    files = sorted(Path(trace_dir).rglob("*.xplane.pb"))
    if not files:
        raise ValueError(f"no trace (*.xplane.pb) under {trace_dir}")
    data = ProfileData.from_file(str(files[-1]))
    total: collections.Counter = collections.Counter()
    calls: collections.Counter = collections.Counter()
    for plane in data.planes:
        for line in plane.lines:
            if "XLAEigen" not in line.name and "PjRtCpuClient" not in line.name:
                continue
            for ev in line.events:
                if ev.name.startswith("ThunkExecutor"):
                    continue
                total[ev.name] += ev.duration_ns
                calls[ev.name] += 1
    return {k: (total[k], calls[k]) for k in total}


def _time_host(run: Run) -> dict[str, Timed]:
    """Time the run's host GA and trial recording: {"ga": ..., "record": ...}, each a `Timed`
    put in place of its method."""
    timers = {"ga": Timed(run._run_ga), "record": Timed(run._record)}
    run._run_ga, run._record = timers["ga"], timers["record"]
    return timers


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--net", choices=["snn", "mlp"], default="snn")
    ap.add_argument("--N", type=int, default=20000)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--warmup", type=int, default=300, help="env steps before the trace")
    ap.add_argument("--top", type=int, default=25)
    ap.add_argument("--out", type=Path, default=Path("results/bench_profile"))
    ap.add_argument(
        "--checkpoint", type=Path, help="profile this saved run (--net, --N, --seeds unused)"
    )
    args = ap.parse_args(argv)
    if args.N < 10 or args.seconds <= 0 or args.seeds < 1:
        ap.error("--N must be >= 10, --seconds > 0 and --seeds >= 1")
    if args.checkpoint is None:
        case = EngineCase(args.net, args.N, args.seeds)
        case.warm_up(args.warmup)
        run, name = case.run, f"{args.net}-N{args.N}-S{args.seeds}"
    else:
        run = Run.load(args.checkpoint)  # a missing or foreign file: ValueError naming it
        if run.finished.all():
            ap.error(f"{args.checkpoint} has no trials left to run (a finished run)")
        steps0 = run.steps_taken
        while run.steps_taken - steps0 < args.warmup:
            run.advance()
        args.net, args.N, args.seeds = run.config.net, run.config.N, len(run.seeds)
        name = args.checkpoint.name.removesuffix(".ckpt")
    host = _time_host(run)
    with tempfile.TemporaryDirectory() as trace_dir:
        jax.profiler.start_trace(trace_dir)
        start, steps0, calls = time.perf_counter(), run.steps_taken, 0
        trials0, ga0 = run.trials_done.sum(), run.counters["ga_events"].sum()
        while time.perf_counter() - start < args.seconds:
            run.advance()
            calls += 1
        jax.block_until_ready(run.state)
        wall = time.perf_counter() - start
        jax.profiler.stop_trace()
        steps = run.steps_taken - steps0
        trials = int(run.trials_done.sum() - trials0)
        ga_events = int(run.counters["ga_events"].sum() - ga0)
        ops = op_totals(trace_dir)
    host_s = {k: sum(t.times) for k, t in host.items()}
    ranked = sorted(ops.items(), key=lambda kv: -kv[1][0])
    rows = [
        {
            "op": k,
            "us_per_step": ns / 1e3 / steps,
            "calls_per_step": n / steps,
            "us_per_call": ns / 1e3 / n,
        }  # fmt: skip
        for k, (ns, n) in ranked
    ]
    result = {
        "command": "python -m experiments.bench.profile_step " + " ".join(argv or sys.argv[1:]),
        "machine": machine_info(),
        "net": args.net,
        "N": args.N,
        "seeds": args.seeds,
        "checkpoint": None if args.checkpoint is None else str(args.checkpoint),
        "steps": steps,
        "wall_ms_per_step": 1e3 * wall / steps,
        "device_calls": calls,
        "trials": trials,
        "ga_events": ga_events,
        "host_s": host_s,
        "wall_s": wall,
        "ops": rows,
    }
    print(f"{args.net} N={args.N} S={args.seeds}: {steps} steps in {wall:.1f} s "
          f"({1e3 * wall / steps:.2f} ms/step while traced), {steps / calls:.1f} steps per "
          f"device call, {trials} trials, a GA event per {steps / max(ga_events, 1):.1f} steps; "
          f"host GA {host_s['ga']:.1f} s, records {host_s['record']:.1f} s")  # fmt: skip
    print(f"{'us/step':>9} {'calls/step':>10} {'us/call':>9}  op")
    for r in rows[: args.top]:
        us, calls, per = r["us_per_step"], r["calls_per_step"], r["us_per_call"]
        print(f"{us:9.1f} {calls:10.2f} {per:9.1f}  {r['op']}")
    path = args.out / f"{name}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, result)
    print(f"saved {path}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
