"""The step loop's speed beside the engine of a baseline commit and beside `xcsf` (issue 37).

    python -m experiments.bench.speed                 # every case, about 15 minutes on 2 cores
    python -m experiments.bench.speed --quick         # SNN and MLP at N = 20000 only
    python -m experiments.bench.speed --baseline 467ca6c --seconds 6 --rounds 3

Each case runs in a child process per engine: this checkout's, and the baseline commit's from a
git worktree (made once, detached, under results/bench_speed/). Both children build a `Run` on
the grid world, prefill its population with N random classifiers as covering draws them (what
the benchmark engine's `prefill` does in both engines; each child imports it from its own
checkout, `experiments.bench.engine` or, in commits from before issue 40's layout such as the
default baseline, `experiments.bench_engine`: the steady state without the ~20 steps per
classifier covering takes to fill it), step until `--warmup` steps, then time blocks
of `--seconds` of `Run.advance` (GA included). The engines alternate, round by round, so that
load from other processes hits both alike; a case's ratio is the median over rounds of the
per-round ratio. `xcsf` (pip xcsf: one thread, condition rule_neural, NLMS prediction, as
`experiments.bench.engine.make_xcsf` sets it up) runs one explore + exploit pair per block on a
numpy copy of the grid.

Figures: env steps per second (steps x seeds / wall seconds), compile seconds of the first step,
and the programs compiled after warm-up (counted with `jax.monitoring`; 0 means no
recompilation). Results go to results/bench_speed/<date>.json, and `--write-doc` rewrites the
table of docs/benchmarks.md between its markers.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

from experiments.common import format_table, machine_info

ROOT = Path(__file__).resolve().parents[2]
OUT_DIR = ROOT / "results" / "bench_speed"
DOC = ROOT / "docs" / "benchmarks.md"
BEGIN, END = "<!-- bench_speed:begin -->", "<!-- bench_speed:end -->"
GRID_TCS = {"tcs": True, "phi": 0.45, "rho": 0.005, "timeout": 20}

# name: (config fields, seeds). max_hidden 16 is the paper's cap.
CASES = {
    "snn N=20000 S=1": ({"net": "snn", "N": 20000, "max_hidden": 16}, 1),
    "mlp N=20000 S=1": ({"net": "mlp", "N": 20000, "max_hidden": 16}, 1),
    "snn-tcs N=20000 S=1": ({"net": "snn", "N": 20000, "max_hidden": 16, **GRID_TCS}, 1),
    "mlp-tcs N=20000 S=1": ({"net": "mlp", "N": 20000, "max_hidden": 16, **GRID_TCS}, 1),
    "snn N=2000 S=16": ({"net": "snn", "N": 2000, "max_hidden": 16}, 16),
}
QUICK = ["snn N=20000 S=1", "mlp N=20000 S=1"]

# The child: only APIs both engines have (Run, the benchmark engine's prefill, XCSFConfig).
CHILD = r"""
import importlib, json, resource, sys, time
import jax
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run

case = json.loads(sys.argv[1])
prefill = importlib.import_module(case["engine_module"]).prefill
compiles = [0]
def listen(event, duration, **kw):
    if "backend_compile" in event:
        compiles[0] += 1
jax.monitoring.register_event_duration_secs_listener(listen)
cfg = XCSFConfig(**case["config"])
run = Run("gridworld", cfg, seeds=list(range(case["seeds"])), n_trials=2**40, probes=False)
prefill(run, jax.random.PRNGKey(12345))
start = time.perf_counter()
run.step()
compile_s = time.perf_counter() - start
while run.steps_taken < case["warmup"]:
    run.advance()
before = compiles[0]
rates = []
for _ in range(case["blocks"]):
    steps0, start = run.steps_taken, time.perf_counter()
    while time.perf_counter() - start < case["seconds"]:
        run.advance()
    rates.append((run.steps_taken - steps0) * case["seeds"] / (time.perf_counter() - start))
print("RESULT " + json.dumps({
    "rates": rates, "compile_s": compile_s, "recompiles": compiles[0] - before,
    "maxrss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    "ga_events": int(run.counters["ga_events"].sum()), "steps": int(run.steps_taken),
}))
"""

XCSF_CHILD = r"""
import importlib, json, sys, time
case = json.loads(sys.argv[1])
XcsfCase = importlib.import_module(case["engine_module"]).XcsfCase
c = XcsfCase(case["N"])
c.warm_up(case["warmup_trials"])
rates = []
for _ in range(case["blocks"]):
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < case["seconds"]:
        steps += c.trial()
    rates.append(steps / (time.perf_counter() - start))
print("RESULT " + json.dumps({"rates": rates}))
"""


def baseline_tree(commit: str) -> Path:
    """A detached worktree of `commit` under results/bench_speed/, made once."""
    full = subprocess.run(
        ["git", "rev-parse", commit], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    path = OUT_DIR / f"baseline-{full[:7]}"
    if not (path / "jaxlcs").is_dir():
        OUT_DIR.mkdir(parents=True, exist_ok=True)
        subprocess.run(
            ["git", "worktree", "add", "--detach", str(path), full],
            cwd=ROOT,
            check=True,
            capture_output=True,
        )
    return path


def engine_module(root: Path) -> str:
    """The benchmark engine's module in the checkout at `root`: `experiments.bench.engine`, or
    `experiments.bench_engine` in commits from before issue 40 moved it (the default baseline)."""
    if (root / "experiments" / "bench" / "engine.py").is_file():
        return "experiments.bench.engine"
    if (root / "experiments" / "bench_engine.py").is_file():
        return "experiments.bench_engine"
    raise FileNotFoundError(f"{root} has no experiments/bench/engine.py or bench_engine.py")


def child(root: Path, code: str, case: dict, timeout: float = 900) -> dict:
    """Run `code` with `root` first on the path (that engine's packages); its RESULT line."""
    env = {**os.environ, "PYTHONPATH": str(root)}
    proc = subprocess.run(
        [sys.executable, "-c", code, json.dumps(case)],
        cwd=root,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    for line in proc.stdout.splitlines():
        if line.startswith("RESULT "):
            return json.loads(line[len("RESULT ") :])
    raise RuntimeError(f"benchmark child in {root} failed:\n{proc.stderr[-3000:]}")


def bench(args) -> dict:
    names = QUICK if args.quick else list(CASES)
    base = baseline_tree(args.baseline)
    engines = {"head": ROOT, "baseline": base}
    modules = {e: engine_module(root) for e, root in engines.items()}
    results: dict = {}
    for name in names:
        fields, seeds = CASES[name]
        case = {
            "config": fields,
            "seeds": seeds,
            "warmup": args.warmup,
            "blocks": args.blocks,
            "seconds": args.seconds,
        }
        runs = {e: [] for e in engines}
        for r in range(args.rounds):
            for engine, root in engines.items():
                print(f"{name}: round {r + 1} {engine}", flush=True)
                runs[engine].append(child(root, CHILD, {**case, "engine_module": modules[engine]}))
        per_round = [
            float(np.median(h["rates"]) / np.median(b["rates"]))
            for h, b in zip(runs["head"], runs["baseline"], strict=True)
        ]
        results[name] = {
            "config": fields,
            "seeds": seeds,
            "runs": runs,
            "head_steps_per_s": float(np.median([np.median(x["rates"]) for x in runs["head"]])),
            "baseline_steps_per_s": float(
                np.median([np.median(x["rates"]) for x in runs["baseline"]])
            ),
            "speedup": float(np.median(per_round)),
            "per_round_speedup": per_round,
            "compile_s": float(np.median([x["compile_s"] for x in runs["head"]])),
            "recompiles": max(x["recompiles"] for x in runs["head"]),
        }
    if not args.quick and not args.no_xcsf:
        xcase = {"N": 2000, "warmup_trials": 20, "blocks": args.blocks, "seconds": args.seconds}
        xcase["engine_module"] = modules["head"]
        x = [child(ROOT, XCSF_CHILD, xcase) for _ in range(args.rounds)]
        xrate = float(np.median([np.median(r["rates"]) for r in x]))
        results["xcsf N=2000 S=1"] = {"head_steps_per_s": xrate, "runs": x}
        s16 = results.get("snn N=2000 S=16")
        if s16:
            s16["vs_xcsf"] = s16["head_steps_per_s"] / xrate
    return {
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": "python -m experiments.bench.speed " + " ".join(sys.argv[1:]),
        "machine": machine_info(),
        "load_average": os.getloadavg(),
        "baseline": args.baseline,
        "results": results,
    }


def table(result: dict) -> str:
    header = ["case", "steps/s (HEAD)", "steps/s (baseline)", "speed-up", "compile s", "recompiles"]
    rows = []
    for name, r in result["results"].items():
        if "baseline_steps_per_s" not in r:
            rows.append([name, f"{r['head_steps_per_s']:.0f}", "", "", "", ""])
            continue
        extra = f" ({r['vs_xcsf']:.1f}x xcsf)" if "vs_xcsf" in r else ""
        rows.append(
            [
                name,
                f"{r['head_steps_per_s']:.0f}",
                f"{r['baseline_steps_per_s']:.0f}",
                f"{r['speedup']:.2f}x{extra}",
                f"{r['compile_s']:.1f}",
                str(r["recompiles"]),
            ]
        )
    return format_table(header, rows)


def write_doc(result: dict) -> None:
    m = result["machine"]
    body = "\n".join(
        [
            BEGIN,
            f"Machine: {m.get('cpu', '?')}, {m.get('cores', '?')} cores; "
            f"1-minute load average at the end {result['load_average'][0]:.1f}; "
            f"{result['date']}; baseline engine {result['baseline']}.",
            f"Command: `{result['command']}`",
            "",
            "```",
            table(result),
            "```",
            END,
        ]
    )
    text = DOC.read_text() if DOC.exists() else ""
    if BEGIN in text and END in text:
        text = text[: text.index(BEGIN)] + body + text[text.index(END) + len(END) :]
    else:
        text = body + "\n\n" + text
    DOC.write_text(text)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="SNN and MLP at N = 20000 only")
    ap.add_argument("--baseline", default="467ca6c", help="commit of the baseline engine")
    ap.add_argument("--seconds", type=float, default=5.0, help="seconds per timed block")
    ap.add_argument("--blocks", type=int, default=2, help="timed blocks per child")
    ap.add_argument("--rounds", type=int, default=2, help="rounds of alternating engines")
    ap.add_argument("--warmup", type=int, default=300, help="steps before timing")
    ap.add_argument("--no-xcsf", action="store_true", help="leave out the xcsf reference")
    ap.add_argument("--write-doc", action="store_true", help="rewrite docs/benchmarks.md's table")
    ap.add_argument("--from-json", type=Path, help="print (and --write-doc) a saved result")
    args = ap.parse_args(argv)
    if args.from_json is not None:
        result = json.loads(args.from_json.read_text())
        print(table(result))
        if args.write_doc:
            write_doc(result)
        return result
    for flag in ("seconds", "blocks", "rounds"):
        if getattr(args, flag) <= 0:
            raise ValueError(f"--{flag} must be > 0, got {getattr(args, flag)!r}")
    result = bench(args)
    print(table(result))
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    path = OUT_DIR / f"{result['date'].replace(':', '')}.json"
    path.write_text(json.dumps(result, indent=1) + "\n")
    print(f"saved {path}")
    if args.write_doc:
        write_doc(result)
        print(f"table written to {DOC}")
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
