"""Spiking vs MLP N-XCSF on the noisy continuous grid world (paper Sect. 7, Table 1).

    python -m experiments.grid_nxcsf --quick              # minutes on 2 CPU cores
    python -m experiments.grid_nxcsf --paper --net both   # N = 20000, 20000 trials, 10 seeds

Each network kind runs as one batched `jaxlcs.runner.Run` over all seeds. A run checkpoints to
`<out>/<net>.ckpt` as it goes and resumes from there when restarted; a finished kind is stored in
`<out>/summary.json` and `<out>/<net>_curves.npz` and skipped on a rerun (unless --force).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from experiments.common import (
    experiment_parser,
    format_table,
    machine_info,
    mean_std_text,
    read_json,
    write_json,
)
from jaxlcs import metrics
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run

ENV = "gridworld"
PROFILES = {
    # Small enough for minutes on 2 cores, large enough that exploit steps fall well below random.
    "quick": {"N": 300, "trials": 600, "seeds": 2, "max_hidden": 6},
    "paper": {"N": 20000, "trials": 20000, "seeds": 10, "max_hidden": 16},
}
# Paper Table 1 (means of 10 runs) and its p-values for SNN vs MLP.
PAPER = {
    "stability": {"mlp": 11453.5, "snn": 8280.5, "p": 0.13},
    "mutation": {"mlp": 0.45, "snn": 0.108, "p": 8.6e-10},
    "neurons": {"mlp": 2.01, "snn": 4.623, "p": 1.5e-4},
    "connectivity": {"mlp": 84.95, "snn": 72.33, "p": 5e-4},
    "macroclassifiers": {"mlp": 11237.3, "snn": 3006.9, "p": 1.08e-6},
}
METRIC_SOURCE = {  # Table 1 column -> final population statistic
    "mutation": "mu",
    "neurons": "connected",
    "connectivity": "connectivity",
    "macroclassifiers": "macroclassifiers",
}


def per_seed_metrics(results: dict) -> dict[str, list]:
    """Table 1's columns per seed from `Run.results()`; stability is None for unstabilised seeds."""
    seeds = results["seeds"]
    out = {
        "stability": [s["time_to_stability"] if s["stabilised"] else None for s in seeds],
        "stabilised": [s["stabilised"] for s in seeds],
    }
    for col, stat in METRIC_SOURCE.items():
        out[col] = [s["final"][stat] for s in seeds]
    tail = max(1, results["n_trials"] // 20)  # last 10% of exploit trials
    out["final_exploit_steps"] = [
        float(np.mean(s["curves"]["exploit_steps"][-tail:])) for s in seeds
    ]
    return out


def save_curves(path: Path, results: dict) -> None:
    """Per-seed curves as [S, T] arrays (every seed runs the same number of each trial type)."""
    keys = results["seeds"][0]["curves"].keys()
    arrays = {k: np.stack([s["curves"][k] for s in results["seeds"]]) for k in keys}
    arrays["seeds"] = np.array([s["seed"] for s in results["seeds"]])
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def summarise_config(results: dict) -> dict:
    m = per_seed_metrics(results)
    entry = {
        "config": results["config"],
        "n_trials": results["n_trials"],
        "wall_time_s": results["wall_time"],
        "env_steps": results["steps_taken"],
        "seeds": [s["seed"] for s in results["seeds"]],
        "counters": {
            k: [s[k] for s in results["seeds"]]
            for k in ("ga_events", "growth_refused", "removal_refused", "cover_failures")
        },
        "stabilised": m["stabilised"],
        "metrics": {},
    }
    for col in ["stability", *METRIC_SOURCE, "final_exploit_steps"]:
        vals = [np.nan if v is None else v for v in m[col]]
        entry["metrics"][col] = metrics.summarise(vals)
    return entry


def table(summary: dict) -> str:
    nets = [n for n in ("mlp", "snn") if n in summary["configs"]]
    header = [
        "metric",
        *[f"{n} (ours)" for n in nets],
        *[f"{n} (paper)" for n in nets],
        "p (ours)",
        "p (paper)",
    ]
    rows = []
    for col in ["stability", *METRIC_SOURCE, "final_exploit_steps"]:
        ours = []
        for n in nets:
            vals = summary["configs"][n]["metrics"][col]["values"]
            text = mean_std_text([np.nan if v is None else v for v in vals])
            if col == "stability":
                text += f" ({summary['configs'][n]['metrics'][col]['n']}/{len(vals)} stable)"
            ours.append(text)
        paper = [str(PAPER.get(col, {}).get(n, "")) for n in nets]
        p_ours = ""
        if len(nets) == 2:
            a, b = (summary["configs"][n]["metrics"][col]["values"] for n in nets)
            _, p, n1, n2 = metrics.ttest(
                [np.nan if v is None else v for v in a], [np.nan if v is None else v for v in b]
            )
            p_ours = "n/a" if not np.isfinite(p) else f"{p:.3g}"
        rows.append([col, *ours, *paper, p_ours, str(PAPER.get(col, {}).get("p", ""))])
    return format_table(header, rows)


def make_config(net: str, n: int, max_hidden: int) -> XCSFConfig:
    """The paper's parameters (XCSFConfig defaults) at population size n."""
    return XCSFConfig(net=net, N=n, max_hidden=max_hidden)


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(__doc__, "the quick profile", "N=20000, 20000 trials, 10 seeds")
    ap.add_argument("--net", choices=["snn", "mlp", "both"], default="both")
    ap.add_argument("--N", type=int, help="population size")
    ap.add_argument("--max-hidden", type=int, dest="max_hidden")
    args = ap.parse_args(argv)
    name = "paper" if args.paper else "quick"
    profile = PROFILES[name]
    n_seeds = args.seeds or profile["seeds"]
    n_trials = args.trials or profile["trials"]
    out = args.out or Path("results") / f"grid_nxcsf-{name}"
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    summary = read_json(summary_path)
    summary.setdefault("configs", {})
    summary["experiment"] = "grid_nxcsf"
    summary["profile"] = name
    summary["machine"] = machine_info()
    nets = ["snn", "mlp"] if args.net == "both" else [args.net]
    for net in nets:
        if net in summary["configs"] and not args.force:
            print(f"{net}: finished earlier, skipping (use --force to rerun)")
            continue
        config = make_config(net, args.N or profile["N"], args.max_hidden or profile["max_hidden"])
        ckpt = out / f"{net}.ckpt"
        run = None
        if ckpt.exists() and not args.force:
            run = Run.load(ckpt)
            if run.config != config or run.n_trials != n_trials or len(run.seeds) != n_seeds:
                print(f"{net}: checkpoint {ckpt} is for other settings; starting afresh")
                run = None
            else:
                print(f"{net}: resuming from {ckpt} ({int(run.trials_done.sum())} trials done)")
        if run is None:
            run = Run(ENV, config, seeds=list(range(n_seeds)), n_trials=n_trials)
        results = run.run(progress=not args.no_progress, checkpoint=ckpt, desc=f"{net} grid")
        save_curves(out / f"{net}_curves.npz", results)
        summary["configs"][net] = summarise_config(results)
        write_json(summary_path, summary)
        ckpt.unlink(missing_ok=True)
    print(table(summary))
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
