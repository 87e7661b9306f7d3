"""Tabular Q-learning baseline on the noisy grid world ([P] Sect. 6 after Table 1, and Sect. 8.2).

    python -m experiments.grid_qlearning --quick                 # under a minute on 2 CPU cores
    python -m experiments.grid_qlearning --paper --sweep-alpha   # 10 seeds, alpha in {.1,.2,.5,1}

[P] reports a time to stability of 82.6 on the 0.05 grid (21 x 21 table, "optimal within 500
trials") and steps-to-goal "always > 400" against an optimum of 181.4 on the 0.005 grid (201 x 201).
Each configuration (grid step, alpha, epsilon) runs all its seeds as one batched `qlearning.run`.
When it finishes, its entry goes into `<out>/summary.json` and its curves into
`<out>/<name>_curves.npz`, so a killed run loses no finished configuration. A rerun skips
configurations already stored with the same settings (unless --force).
"""

from __future__ import annotations

import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

import envs
from experiments.common import (
    experiment_parser,
    format_table,
    machine_info,
    mean_std_text,
    read_json,
    require_at_least,
    write_json,
    write_npz,
)
from jaxlcs import metrics
from jaxlcs.baselines import qlearning

GRIDS = {0.05: "gridworld", 0.005: "gridworld-small-step"}
SWEEP_ALPHAS = (0.1, 0.2, 0.5, 1.0)  # SPEC 6.2: bracket [P]'s 82.6
PROFILES = {
    # Trials are explore + exploit per seed (a probe follows each exploit trial).
    "quick": {"seeds": 3, "trials": {0.05: 600, 0.005: 100}},
    # 0.05: four times [P]'s "optimal within 500 trials". 0.005: [P] gives no budget ("within the
    # allotted timeframe"); 2000 trials of up to 2000 moves each take minutes here.
    "paper": {"seeds": 10, "trials": {0.05: 2000, 0.005: 2000}},
}
PAPER = {
    0.05: {"stability": 82.6, "steps": "optimal", "optimum": 18.6},
    0.005: {"stability": None, "steps": "> 400", "optimum": 181.4},
}
CHUNK_TRIALS = 100  # trials per device call, i.e. per progress-bar update
FINAL_FRACTION = 0.1  # "final" = the last 10% of exploit trials


def config_name(step: float, cfg: qlearning.QLearningConfig) -> str:
    return f"step{step:g}-alpha{cfg.alpha:g}-eps{cfg.epsilon:g}"


def summarise_result(res: qlearning.QLearningResult) -> dict:
    """Per-configuration metrics (each a `metrics.summarise` dict over seeds)."""
    curves = res.curves
    tail = max(1, int(round(curves.exploit_steps.shape[1] * FINAL_FRACTION)))
    return {
        "stability": metrics.summarise(res.stability, valid=res.stabilised),
        "final_exploit_steps": metrics.summarise(curves.exploit_steps[:, -tail:].mean(axis=1)),
        "final_optimal_steps": metrics.summarise(
            curves.exploit_optimal_steps[:, -tail:].mean(axis=1)
        ),
        "final_probe_optimal_rate": metrics.summarise(curves.probe_optimal[:, -tail:].mean(axis=1)),
    }


def save_curves(path: Path, res: qlearning.QLearningResult) -> None:
    """Per-seed curves [S, P] (P = trial pairs), plus seeds, stability and stabilised [S]."""
    arrays = {f.name: getattr(res.curves, f.name) for f in dataclasses.fields(res.curves)}
    arrays.update(seeds=res.seeds, stability=res.stability, stabilised=res.stabilised)
    write_npz(path, arrays)


def table(summary: dict) -> str:
    header = [
        "configuration",
        "trials",
        "stability (ours)",
        "stabilised",
        "final exploit steps",
        "optimum",
        "final optimal probes",
        "paper stability",
        "paper steps",
    ]
    rows = []
    for name, entry in summary["configs"].items():
        m = entry["metrics"]
        paper = PAPER[entry["step"]]
        stab = m["stability"]
        rows.append(
            [
                name,
                str(entry["n_trials"]),
                mean_std_text([np.nan if v is None else v for v in stab["values"]]),
                metrics.stabilised_text(stab["n"], stab["n_seeds"]),
                mean_std_text(m["final_exploit_steps"]["values"]),
                f"{m['final_optimal_steps']['mean']:.4g}",
                f"{m['final_probe_optimal_rate']['mean']:.0%}",
                "" if paper["stability"] is None else str(paper["stability"]),
                f"{paper['steps']} (opt {paper['optimum']})",
            ]
        )
    return format_table(header, rows)


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(__doc__, "3 seeds, short runs", "10 seeds, 2000 trials per grid")
    ap.add_argument("--grid", choices=["0.05", "0.005", "both"], default="both")
    ap.add_argument("--alpha", type=float, default=qlearning.QLearningConfig.alpha)
    ap.add_argument("--epsilon", type=float, default=qlearning.QLearningConfig.epsilon)
    ap.add_argument("--sweep-alpha", action="store_true", help=f"0.05 grid at alpha {SWEEP_ALPHAS}")
    args = ap.parse_args(argv)
    require_at_least("--first-seed", args.first_seed, 0)
    name = "paper" if args.paper else "quick"
    profile = PROFILES[name]
    seeds = list(range(args.first_seed, args.first_seed + (args.seeds or profile["seeds"])))
    out = args.out or Path("results") / ("grid_qlearning" + ("" if args.paper else "-quick"))
    out.mkdir(parents=True, exist_ok=True)
    summary_path = out / "summary.json"
    summary = read_json(summary_path)
    summary.setdefault("configs", {})
    summary.update(experiment="grid_qlearning", profile=name, machine=machine_info())

    steps = [0.05, 0.005] if args.grid == "both" else [float(args.grid)]
    plan = []
    for step in steps:
        alphas = SWEEP_ALPHAS if args.sweep_alpha and step == 0.05 else (args.alpha,)
        plan += [(step, a) for a in alphas]
    for step, alpha in plan:
        cfg = qlearning.QLearningConfig(alpha=alpha, epsilon=args.epsilon)
        env, params = envs.make(GRIDS[step])
        n_trials = args.trials or profile["trials"][step]
        settings = {
            "step": step,
            "env": GRIDS[step],
            "env_params": dataclasses.asdict(params),
            "config": dataclasses.asdict(cfg),
            "n_trials": n_trials,
            "seeds": seeds,
        }
        key = config_name(step, cfg)
        stored = summary["configs"].get(key)
        if stored is not None and not args.force:
            if {k: stored.get(k) for k in settings} == settings:
                print(f"{key}: stored earlier, skipping (use --force to rerun)")
                continue
            print(f"{key}: stored with other settings; rerunning")
        start = time.perf_counter()
        with tqdm(total=n_trials, desc=key, unit="trial", disable=args.no_progress) as bar:
            res = qlearning.run(seeds, env, params, cfg, n_trials, CHUNK_TRIALS, bar.update)
        wall = time.perf_counter() - start
        save_curves(out / f"{key}_curves.npz", res)
        summary["configs"][key] = {
            **settings,
            "wall_time_s": wall,
            "stabilised": res.stabilised,
            "metrics": summarise_result(res),
        }
        write_json(summary_path, summary)
    print(table(summary))
    print(f"results in {out}")
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
