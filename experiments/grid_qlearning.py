"""Tabular Q-learning baseline on the noisy grid world ([P] Sect. 6 after Table 1, and Sect. 8.2).

    python -m experiments.grid_qlearning --quick                 # under a minute on 2 CPU cores
    python -m experiments.grid_qlearning --paper --grid 0.05     # 10 seeds, the default reading
    python -m experiments.grid_qlearning --paper --grid 0.05 --reverts  # and each reading reverted
    python -m experiments.grid_qlearning --paper --sweep-alpha   # 10 seeds, alpha in {.1,.2,.5,1}

[P] reports a time to stability of 82.6 on the 0.05 grid (21 x 21 table, "optimal within 500
trials") and steps-to-goal "always > 400" against an optimum of 181.4 on the 0.005 grid (201 x 201).
The defaults are the reading that gives the 82.6 (docs/readings.md): uniformly random explore
moves, alpha = 0.1, first-action ties, exploit trials that do not learn, a probe optimal within n*
of the unjittered start, and explore / exploit trials capped at 100000 moves at step 0.05 (in
effect no cap: none is cut once the table has learnt). At step 0.005 a uniformly random walk needs
far more moves than that to find the goal, so the cap stays at the paper's 2000 there. Probes end
at the env's own cap (200 / 2000 moves), far above the n* (29 / 281) an optimal probe may take, so
the cap decides no probe's optimality; it only ends greedy probes caught in a loop.
Each row reports the time to stability under both probe rules, from the same curves, and each
counted two ways: over explore + exploit trials (2k + 1 for probe k, the LCS's count and the
default) and over explore trials only (k; the only trials that learn under the default reading).
The second halves the first; docs/readings.md weighs it as a reading of [P]'s 82.6.
Each configuration runs all its seeds as one batched `qlearning.run`.
When it finishes, its entry goes into `<out>/summary.json` and its curves into
`<out>/<name>_curves.npz`, so a killed run loses no finished configuration. A rerun skips
configurations already stored with the same settings (unless --force).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

import envs
from envs.gridworld import NOISE_MODELS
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
from jaxlcs import metrics, paper
from jaxlcs.baselines import qlearning

GRIDS = {0.05: "gridworld", 0.005: "gridworld-small-step"}
MAX_MOVES = {0.05: 100000, 0.005: 2000}  # explore / exploit trial caps (module docstring)
# One-at-a-time reverts of the default reading (--reverts): QLearningConfig overrides, plus
# "max_moves" / "noise_model" for the grid.
REVERTS = {
    "epsilon-greedy 0.1": {"policy": "epsilon-greedy"},
    "200-move cap": {"max_moves": 200},
    "alpha 0.2": {"alpha": 0.2},
    "random ties": {"ties": "random"},
    "exploit learns": {"exploit_learns": True},
    "exact n* rule": {"optimal": "exact"},
    "additive noise": {"noise_model": "additive"},
}
RULES = qlearning.OPTIMAL_RULES
COUNTS = metrics.STABILITY_COUNTS  # "all": explore + exploit trials; "explore": explore trials
SWEEP_ALPHAS = (0.1, 0.2, 0.5, 1.0)  # SPEC 6.2: bracket [P]'s 82.6
PROFILES = {
    # Trials are explore + exploit per seed (a probe follows each exploit trial).
    "quick": {"seeds": 3, "trials": {0.05: 600, 0.005: 100}},
    # 0.05: four times [P]'s "optimal within 500 trials". 0.005: [P] gives no budget ("within the
    # allotted timeframe"); 2000 trials of up to 2000 moves each take minutes here.
    "paper": {"seeds": 10, "trials": {0.05: 2000, 0.005: 2000}},
}
PAPER = paper.QLEARNING
CHUNK_TRIALS = 100  # trials per device call, i.e. per progress-bar update
FINAL_FRACTION = 0.1  # "final" = the last 10% of exploit trials


def config_name(step: float, cfg: qlearning.QLearningConfig, params) -> str:
    """E.g. step0.05-uniform-alpha0.1-first-frozen-unjittered-cap100000 (+ -additive)."""
    policy = cfg.policy + (f"{cfg.epsilon:g}" if cfg.policy == "epsilon-greedy" else "")
    learn = "learns" if cfg.exploit_learns else "frozen"
    parts = [f"step{step:g}", policy, f"alpha{cfg.alpha:g}", cfg.ties, learn, cfg.optimal]
    parts.append(f"cap{params.max_steps}")
    if cfg.probe_max_steps is not None:
        parts.append(f"probecap{cfg.probe_max_steps}")
    if params.noise_model != "multiplicative":
        parts.append(params.noise_model)
    return "-".join(parts)


def summarise_result(res: qlearning.QLearningResult) -> dict:
    """Per-configuration metrics (each a `metrics.summarise` dict over seeds).

    stability: under the config's probe rule; stability_<rule>: under each rule of RULES, counted
    over explore + exploit trials; stability_<rule>_explore: the same over explore trials only.
    """
    curves = res.curves
    tail = max(1, int(round(curves.exploit_steps.shape[1] * FINAL_FRACTION)))
    by_rule = {}
    for rule in RULES:
        for count in COUNTS:
            stab, ok = res.stability_under(rule, count)
            by_rule[stability_key(rule, count)] = metrics.summarise(stab, valid=ok)
    return {
        "stability": metrics.summarise(res.stability, valid=res.stabilised),
        **by_rule,
        "final_exploit_steps": metrics.summarise(curves.exploit_steps[:, -tail:].mean(axis=1)),
        "final_optimal_steps": metrics.summarise(
            curves.exploit_optimal_steps[:, -tail:].mean(axis=1)
        ),
        "final_probe_optimal_rate": metrics.summarise(curves.probe_optimal[:, -tail:].mean(axis=1)),
    }


def stability_key(rule: str, count: str) -> str:
    """The metrics key of a stability under `rule`, counted as `count` says."""
    return f"stability_{rule}" + ("" if count == "all" else f"_{count}")


def stability_entry(m: dict, rule: str, count: str) -> dict:
    """`metrics.summarise` dict of one rule and count; entries stored before the explore count
    get it from the all count's values, t = 2k + 1 -> k (`metrics.probe_trial_index`)."""
    key = stability_key(rule, count)
    if key in m:
        return m[key]
    stored = m.get(stability_key(rule, "all"), m["stability"])
    values = [np.nan if v is None else (v - 1) / 2 for v in stored["values"]]
    return metrics.summarise(values)


def save_curves(path: Path, res: qlearning.QLearningResult) -> None:
    """Per-seed curves [S, P] (P = trial pairs), plus seeds, stability and stabilised [S]."""
    arrays = {f.name: getattr(res.curves, f.name) for f in dataclasses.fields(res.curves)}
    arrays.update(seeds=res.seeds, stability=res.stability, stabilised=res.stabilised)
    write_npz(path, arrays)


def table(summary: dict) -> str:
    header = [
        "configuration",
        "trials",
        *(f"stability ({rule} rule, {count} trials)" for rule in RULES for count in COUNTS),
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
        stab = [stability_entry(m, rule, count) for rule in RULES for count in COUNTS]
        rows.append(
            [
                name,
                str(entry["n_trials"]),
                *(
                    f"{mean_std_text([np.nan if v is None else v for v in s['values']])}, "
                    f"{metrics.stabilised_text(s['n'], s['n_seeds'])}"
                    for s in stab
                ),
                mean_std_text(m["final_exploit_steps"]["values"]),
                f"{m['final_optimal_steps']['mean']:.4g}",
                f"{m['final_probe_optimal_rate']['mean']:.0%}",
                "" if paper["stability"] is None else str(paper["stability"]),
                f"{paper['steps']} (opt {paper['optimum']})",
            ]
        )
    return format_table(header, rows)


def parser() -> argparse.ArgumentParser:
    """The command line of `main`."""
    ap = experiment_parser(__doc__, "3 seeds, short runs", "10 seeds, 2000 trials per grid")
    default = qlearning.QLearningConfig()
    ap.add_argument("--grid", choices=["0.05", "0.005", "both"], default="both")
    ap.add_argument("--alpha", type=float, default=default.alpha)
    ap.add_argument(
        "--epsilon", type=float, default=default.epsilon, help="epsilon-greedy's (default 0.1)"
    )
    ap.add_argument(
        "--policy",
        choices=qlearning.POLICIES,
        default=default.policy,
        help=f"explore-trial actions (default {default.policy})",
    )
    ap.add_argument(
        "--ties", choices=qlearning.TIES, default=default.ties, help="greedy ties (default first)"
    )
    ap.add_argument(
        "--exploit-learns",
        action=argparse.BooleanOptionalAction,
        default=default.exploit_learns,
        help="whether exploit trials update Q (default: no)",
    )
    ap.add_argument(
        "--optimal",
        choices=RULES,
        default=default.optimal,
        help="the probe rule that sets 'stabilised' in the curves (both are reported)",
    )
    ap.add_argument(
        "--max-moves",
        type=int,
        help="explore / exploit trial cap (default: 100000 at step 0.05, 2000 at 0.005)",
    )
    ap.add_argument(
        "--probe-max-moves", type=int, help="probe cap (default: the grid's, 200 / 2000)"
    )
    ap.add_argument("--noise-model", choices=NOISE_MODELS, default="multiplicative")
    ap.add_argument("--sweep-alpha", action="store_true", help=f"0.05 grid at alpha {SWEEP_ALPHAS}")
    ap.add_argument(
        "--reverts",
        action="store_true",
        help="0.05 grid: also each reading of the other flags reverted one at a time: "
        + ", ".join(REVERTS),
    )
    return ap


def options(args) -> dict:
    """The learner and grid settings a parsed command line asks for: QLearningConfig fields
    plus "max_moves" (None: the grid's `MAX_MOVES`) and "noise_model" (`make_setting`)."""
    return {
        "alpha": args.alpha,
        "epsilon": args.epsilon,
        "policy": args.policy,
        "ties": args.ties,
        "exploit_learns": args.exploit_learns,
        "optimal": args.optimal,
        "max_moves": args.max_moves,
        "noise_model": args.noise_model,
    }


def make_setting(step: float, opts: dict, probe_max_moves: int | None = None):
    """(env, params, config) of one configuration: the grid of `step` with the trial cap and
    noise model of `opts` (`options`), the probes capped at `probe_max_moves` (None: the grid's
    own cap), and a `QLearningConfig` of the other options."""
    opts = dict(opts)
    max_moves = opts.pop("max_moves") or MAX_MOVES[step]
    noise_model = opts.pop("noise_model")
    env, params = envs.make(GRIDS[step])
    probe_cap = probe_max_moves or params.max_steps  # the grid's own cap
    params = params.replace(max_steps=max_moves, noise_model=noise_model)
    return env, params, qlearning.QLearningConfig(**opts, probe_max_steps=probe_cap)


def main(argv: list[str] | None = None) -> dict:
    args = parser().parse_args(argv)
    require_at_least("--first-seed", args.first_seed, 0)
    for flag in ("max_moves", "probe_max_moves"):
        if getattr(args, flag) is not None:
            require_at_least("--" + flag.replace("_", "-"), getattr(args, flag), 1)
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
    base = options(args)
    plan = []  # (step, settings) in run order, without repeats
    for step in steps:
        alphas = SWEEP_ALPHAS if args.sweep_alpha and step == 0.05 else (args.alpha,)
        variants = [{**base, "alpha": a} for a in alphas]
        if args.reverts and step == 0.05:
            variants += [{**base, **change} for change in REVERTS.values()]
        plan += [(step, v) for v in variants if (step, v) not in plan]
    for step, opts in plan:
        env, params, cfg = make_setting(step, opts, args.probe_max_moves)
        n_trials = args.trials or profile["trials"][step]
        settings = {
            "step": step,
            "env": GRIDS[step],
            "env_params": dataclasses.asdict(params),
            "config": dataclasses.asdict(cfg),
            "n_trials": n_trials,
            "seeds": seeds,
        }
        key = config_name(step, cfg, params)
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
