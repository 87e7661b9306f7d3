"""jaxlcs's MLP N-XCSF beside the `xcsf` C library's rule_neural on the same grid world (issue 38).

    python -m experiments.analysis.crosscheck_xcsf                 # N = 1000, 2000 trials, 5 seeds
    python -m experiments.analysis.crosscheck_xcsf --set explore_selection=roulette
    python -m experiments.analysis.crosscheck_xcsf --learner xcsf  # only xcsf's side (cached)

Both learners run `--trials` explore + exploit trials (alternating, explore first, no probes) per
seed on the noisy continuous grid (`envs.gridworld` defaults; xcsf on its numpy copy
`experiments.bench.engine.GridWorldNp`) at population size `--N`, with the paper's parameters
where both have them: jaxlcs's `experiments.grid_nxcsf.make_config("mlp", N, max_hidden)` plus the
`--set FIELD=VALUE` XCSFConfig overrides (the readings under test); xcsf's
`experiments.bench.engine.make_xcsf` (NLMS linear prediction, 1 initial hidden neuron, at most
16, no crossover, no subsumption, N random classifiers at the start) with p_explore = 1 (every
explore action uniform among the actions of [M]).

Per seed: the exploit steps of each trial, their means per block of `--block` exploit trials, and
the final exploit steps (the mean of the last 10% of exploit trials). A Welch t-test
(`jaxlcs.metrics.ttest`) compares the final exploit steps. Results go to
`results/crosscheck_xcsf/<name>/` (summary.json, curves.npz, curves.png); xcsf's per-seed curves
are also kept in `results/crosscheck_xcsf/_xcsf/` and reused by every name with the same N,
trials and seeds (xcsf's side does not depend on the jaxlcs readings), unless --force.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

from experiments.common import machine_info, read_json, require_at_least, write_json, write_npz
from experiments.grid_nxcsf import make_config
from jaxlcs import metrics
from jaxlcs.config import XCSFConfig

RESULTS = Path("results/crosscheck_xcsf")
LEARNERS = ("jaxlcs", "xcsf")
INITS = ("empty", "random")


def parse_set(items: list[str]) -> dict:
    """`FIELD=VALUE` strings -> XCSFConfig overrides, each VALUE read as its field's type; a
    ValueError names an unknown field or a value that does not read."""
    fields = {f.name: f for f in dataclasses.fields(XCSFConfig)}
    defaults = XCSFConfig()
    out = {}
    for item in items:
        name, sep, text = item.partition("=")
        if not sep:
            raise ValueError(f"--set takes FIELD=VALUE, got {item!r}")
        if name not in fields:
            raise ValueError(f"--set: unknown XCSFConfig field {name!r}; known: {sorted(fields)}")
        kind = type(getattr(defaults, name))
        if kind is bool:
            if text not in ("true", "false", "True", "False", "1", "0"):
                raise ValueError(f"--set {name}: a bool is true or false, got {text!r}")
            out[name] = text in ("true", "True", "1")
        elif kind in (int, float, str):
            try:
                out[name] = kind(text)
            except ValueError as e:
                raise ValueError(f"--set {name}: {text!r} is not a {kind.__name__}") from e
        else:
            raise ValueError(f"--set {name}: fields of type {kind.__name__} are not supported")
    return out


def default_name(n: int, trials: int, seeds: int, overrides: dict) -> str:
    parts = [f"N{n}-T{trials}-S{seeds}"]
    parts += [f"{k}={v}" for k, v in sorted(overrides.items())]
    return "-".join(parts)


def block_means(steps: np.ndarray, block: int) -> np.ndarray:
    """[S, E] exploit steps -> [S, E // block] means per block of `block` exploit trials."""
    s, e = steps.shape
    n = e // block
    return steps[:, : n * block].reshape(s, n, block).mean(axis=2)


def final_steps(steps: np.ndarray) -> np.ndarray:
    """[S, E] exploit steps -> [S] the mean of each seed's last 10% of exploit trials."""
    return metrics.final_mean(steps)


# ------------------------------------------------------------------------------ the learners


def fill_random(run, seed: int) -> None:
    """Give every seed of `run` N random classifiers (`experiments.bench.engine.prefill`: as
    covering draws them, numerosity 1, the config's initial error and fitness) with GA stamps
    ts = 0, as xcsf's pop_init starts its population."""
    import jax

    from experiments.bench.engine import prefill

    prefill(run, jax.random.PRNGKey(seed))
    pop = run.state.pop
    run.state = run.state.replace(pop=pop.replace(ts=pop.ts.at[:, : run.config.N].set(0.0)))


def run_jaxlcs(
    config: XCSFConfig, seeds: list[int], trials: int, progress: bool, init: str = "empty"
) -> dict:
    """All seeds as one batched `jaxlcs.runner.Run` (no probes): exploit steps and goals [S, E].
    init "empty": the population starts empty (covering fills it, SPEC 1.3); "random": N random
    classifiers (`fill_random`)."""
    from jaxlcs.runner import Run

    start = time.perf_counter()
    run = Run("gridworld", config, seeds, trials, probes=False)
    if init == "random":
        fill_random(run, 1_000_003 + seeds[0])
    res = run.run(progress=progress, desc=f"jaxlcs mlp N={config.N}")
    curves = [s["curves"] for s in res["seeds"]]
    e = trials // 2
    return {
        "exploit_steps": np.array([c["exploit_steps"][:e] for c in curves], float),
        "exploit_goal": np.array([c["exploit_goal"][:e] for c in curves], bool),
        "macroclassifiers": np.array([s["final"]["macroclassifiers"] for s in res["seeds"]]),
        "wall_s": time.perf_counter() - start,
    }


def run_xcsf_seed(n: int, seed: int, trials: int) -> tuple[np.ndarray, np.ndarray, int]:
    """One xcsf run: exploit steps and goals [E], and the final number of macroclassifiers."""
    from experiments.bench.engine import GridWorldNp, make_xcsf

    xcs = make_xcsf(n, seed)
    xcs.set_params(p_explore=1.0)  # explore: always pa_rand_action (uniform over [M]'s actions)
    env = GridWorldNp(seed)
    steps, goals = [], []
    for trial in range(trials):
        explore = trial % 2 == 0
        obs = env.reset()
        xcs.init_trial()
        k, over, goal = 0, False, False
        while not over:
            xcs.init_step()
            obs, reward, goal, over = env.act(xcs.decision(obs, explore))
            xcs.update(reward, goal)
            xcs.end_step()
            k += 1
        xcs.end_trial()
        if not explore:
            steps.append(k)
            goals.append(goal)
    return np.array(steps, float), np.array(goals, bool), int(xcs.pset_size())


def run_xcsf(n: int, seeds: list[int], trials: int, cache: Path | None, force: bool) -> dict:
    """xcsf's side, seed by seed, from `cache` (an .npz) where it holds these seeds."""
    if cache is not None and cache.exists() and not force:
        with np.load(cache) as z:
            return {k: z[k] for k in z.files}
    start = time.perf_counter()
    rows = [run_xcsf_seed(n, s, trials) for s in seeds]
    out = {
        "exploit_steps": np.stack([r[0] for r in rows]),
        "exploit_goal": np.stack([r[1] for r in rows]),
        "macroclassifiers": np.array([r[2] for r in rows], float),
        "wall_s": np.asarray(time.perf_counter() - start),
    }
    if cache is not None:
        cache.parent.mkdir(parents=True, exist_ok=True)
        write_npz(cache, out)
    return out


# ------------------------------------------------------------------------------ summary


def summarise(side: dict, block: int) -> dict:
    steps = np.asarray(side["exploit_steps"], float)
    blocks = block_means(steps, block)
    final = final_steps(steps)
    mean_curve = blocks.mean(axis=0)
    return {
        "final_exploit_steps": final.tolist(),
        "final_mean": float(final.mean()),
        "final_sd": float(final.std(ddof=1)) if final.size > 1 else 0.0,
        "block_mean_curve": mean_curve.tolist(),
        "best_block": float(mean_curve.min()) if mean_curve.size else float("nan"),
        "best_block_index": int(mean_curve.argmin()) if mean_curve.size else -1,
        "per_seed_best_block": blocks.min(axis=1).tolist() if blocks.size else [],
        "final_goal_fraction": float(
            np.asarray(side["exploit_goal"])[:, -max(1, steps.shape[1] // 10) :].mean()
        ),
        "macroclassifiers": np.asarray(side["macroclassifiers"], float).tolist(),
        "wall_s": float(np.asarray(side["wall_s"])),
    }


def compare(summary: dict) -> dict:
    """Welch's t-test of jaxlcs's against xcsf's final exploit steps."""
    a = summary["jaxlcs"]["final_exploit_steps"]
    b = summary["xcsf"]["final_exploit_steps"]
    t, p, n1, n2 = metrics.ttest(np.asarray(a), np.asarray(b), equal_var=False)
    return {"t": t, "p": p, "n_jaxlcs": n1, "n_xcsf": n2, "test": "welch"}


def plot(summary: dict, curves: dict, block: int, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7, 4))
    ax = fig.add_subplot()
    for name, color in (("jaxlcs", "tab:blue"), ("xcsf", "tab:orange")):
        if name not in summary:
            continue
        blocks = block_means(curves[f"{name}_exploit_steps"], block)
        m, s = blocks.mean(axis=0), blocks.std(axis=0)
        x = (np.arange(m.size) + 1) * block * 2  # explore + exploit trials at each block's end
        label = (
            f"{name} (final {summary[name]['final_mean']:.1f} ± {summary[name]['final_sd']:.1f})"
        )
        ax.plot(x, m, color=color, label=label)
        ax.fill_between(x, m - s, m + s, color=color, alpha=0.2)
    ax.set_xlabel("explore + exploit trials")
    ax.set_ylabel(f"exploit steps (mean of {block} exploit trials)")
    cmp = summary.get("welch")
    title = f"grid world, N = {summary['N']}, {summary['n_seeds']} seeds"
    if cmp:
        title += f"; Welch p = {cmp['p']:.3g}"
    ax.set_title(title)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def report(summary: dict) -> str:
    lines = [f"{summary['name']}: N = {summary['N']}, {summary['trials']} trials"]
    for name in LEARNERS:
        if name not in summary:
            continue
        s = summary[name]
        curve = " ".join(f"{v:.1f}" for v in s["block_mean_curve"])
        lines.append(
            f"  {name:6s} final {s['final_mean']:.1f} ± {s['final_sd']:.1f} "
            f"(goal {100 * s['final_goal_fraction']:.1f}%), best block {s['best_block']:.1f}; "
            f"blocks {curve}"
        )
    if "welch" in summary:
        w = summary["welch"]
        lines.append(f"  Welch t = {w['t']:.3f}, p = {w['p']:.3g}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--N", type=int, default=1000, help="population size (default 1000)")
    ap.add_argument("--trials", type=int, default=2000, help="explore + exploit trials per seed")
    ap.add_argument("--seeds", type=int, default=5, help="number of seeds (F..F+S-1)")
    ap.add_argument("--first-seed", type=int, default=0, dest="first_seed")
    ap.add_argument("--max-hidden", type=int, default=16, dest="max_hidden")
    ap.add_argument("--block", type=int, default=100, help="exploit trials per block (100)")
    ap.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help="an XCSFConfig override for jaxlcs (repeatable), e.g. explore_selection=roulette",
    )
    ap.add_argument(
        "--init",
        choices=INITS,
        default="empty",
        help="jaxlcs's initial population: empty, covering fills it (default); random: N random "
        "classifiers, as xcsf's pop_init",
    )
    ap.add_argument("--learner", choices=["both", *LEARNERS], default="both")
    ap.add_argument("--name", help="results folder name (default from N, trials, seeds, --set)")
    ap.add_argument("--out", type=Path, default=RESULTS, help="results root")
    ap.add_argument("--force", action="store_true", help="rerun xcsf even where it is cached")
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    require_at_least("--N", args.N, 1)
    require_at_least("--trials", args.trials, 2)
    require_at_least("--seeds", args.seeds, 1)
    require_at_least("--block", args.block, 1)
    overrides = parse_set(args.set)
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    name = args.name or default_name(args.N, args.trials, args.seeds, overrides)
    if args.init != "empty" and not args.name:
        name += f"-init={args.init}"
    if args.first_seed and not args.name:
        name += f"-F{args.first_seed}"
    out = args.out / name
    out.mkdir(parents=True, exist_ok=True)
    config = make_config("mlp", args.N, args.max_hidden, **overrides)
    summary = read_json(out / "summary.json") or {}
    curves = {}
    if (out / "curves.npz").exists():
        with np.load(out / "curves.npz") as z:
            curves = {k: z[k] for k in z.files}
    summary |= {
        "name": name,
        "N": args.N,
        "trials": args.trials,
        "seeds": seeds,
        "n_seeds": len(seeds),
        "block": args.block,
        "overrides": overrides,
        "init": args.init,
        "jaxlcs_config": dataclasses.asdict(config),
        "xcsf_settings": "experiments.bench.engine.make_xcsf + p_explore = 1",
        "command": " ".join(
            ["python -m experiments.analysis.crosscheck_xcsf", *(argv or sys.argv[1:])]
        ),
        "machine": machine_info(),
    }
    cache = args.out / "_xcsf" / f"N{args.N}-T{args.trials}-S{args.seeds}-F{args.first_seed}.npz"
    if args.learner in ("both", "xcsf") or cache.exists():
        # --learner jaxlcs still shows xcsf's side where it is cached (reading it costs nothing)
        force = args.force and args.learner != "jaxlcs"
        side = run_xcsf(args.N, seeds, args.trials, cache, force)
        summary["xcsf"] = summarise(side, args.block)
        curves |= {f"xcsf_{k}": np.asarray(side[k]) for k in ("exploit_steps", "exploit_goal")}
    if args.learner in ("both", "jaxlcs"):
        side = run_jaxlcs(config, seeds, args.trials, not args.no_progress, args.init)
        summary["jaxlcs"] = summarise(side, args.block)
        curves |= {f"jaxlcs_{k}": np.asarray(side[k]) for k in ("exploit_steps", "exploit_goal")}
    if "jaxlcs" in summary and "xcsf" in summary:
        summary["welch"] = compare(summary)
    write_npz(out / "curves.npz", curves)
    write_json(out / "summary.json", summary)
    plot(summary, curves, args.block, out / "curves.png")
    print(report(summary))
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
