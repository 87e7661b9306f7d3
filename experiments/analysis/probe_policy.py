"""Why a grid run's probes are not optimal, and whether its greedy policy holds still between
trials: the diagnostics behind the README's account of TCS stability (SPEC 5.2).

    python -m experiments.analysis.probe_policy results/<run>/snn.ckpt
    python -m experiments.analysis.probe_policy <run>.ckpt --probes 200 --follow 120 \\
        --follow-probes 8

For each seed of a grid checkpoint (`jaxlcs.runner.Run.save`; a run with probes):

- frozen policy: `--probes` probes (keys 0, 1, ...) replayed greedily from the jittered probe
  start on a copy of the seed's state (`Run.play`; probes do not learn, SPEC 1.1). Each is
  optimal as the run counts it (`runner.probe_optimal`), or fails for one of four causes:
  - cap: it did not reach the goal;
  - away: it took more than n* moves, some of them away from the goal (W or S);
  - wall: it took more than n* moves, all toward the goal, one or more of them clipped by a wall
    (the jittered start is off the lattice, so a move into a wall can gain less than a step);
  - formations: exactly n* moves but more [M] formations than ceil(n* / timeout) (TCS only).
  Also the share that reached the goal in the fewest formations however many moves (the
  `stability_formations` reading, `metrics.optimal_probes`; TCS runs only, n/a otherwise), the
  moves per probe clipped at a wall and taken away from the goal, and the formations over the
  fewest.
- recorded: the run's own probes (its curves): the optimal share over the last `--probes` and
  the longest optimal streak so far (stability needs 50, SPEC 5.2).
- with `--follow T`: the run continues on a copy (its explore and exploit trials learn and its GA
  runs, nothing is saved; a finished run goes on past its end) for T trials per seed, probes
  included, and after each the frozen policy is replayed on `--follow-probes` probes (the same
  keys each time). A policy that is optimal on every probe after most trials can give a
  50-probe streak; one whose share moves from trial to trial cannot, however good it is on
  average.

Prints a table and writes the figures as JSON (default: <checkpoint>.probes.json).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from envs.gridworld import GridParams
from experiments.common import format_table, require_at_least, write_json
from jaxlcs import metrics, tcs, xcsf
from jaxlcs.runner import Run, probe_optimal

CAUSES = ("cap", "away", "wall", "formations")
FOLLOW_PROBE_KEY = 0  # the frozen-policy replays after each followed trial use keys 0, 1, ...


def _probe_record(before, after, out):
    """One probe step: the true position before and after, and the trial's counts so far."""
    return {
        "before": before.env_state.pos,
        "after": after.env_state.pos,
        "formations": out.formations,
        "goal": out.goal,
        "opt": out.opt,
    }


def classify(run: Run, record: dict) -> dict:
    """One replayed probe (the rows `Run.play` gives for `_probe_record`): moves, n*, [M]
    formations, whether it is optimal, and if not its cause (module docstring)."""
    steps = len(record["opt"])
    opt = int(record["opt"][-1])
    goal = bool(record["goal"][-1])
    formations = int(record["formations"][-1])
    # The last row's `after` is the next trial's start (Run.play), so its move is not known.
    move = (record["after"] - record["before"])[:-1]
    gain = move.sum(-1)
    full = run.env_params.step
    tol = 1e-4 * full
    away = int((gain < -tol).sum())
    clipped = int((np.abs(move).sum(-1) < full - tol).sum())  # in any direction
    is_tcs, timeout = run.config.tcs, run.config.timeout
    fewest = int(tcs.optimal_formations(opt, timeout)) if is_tcs else 1
    optimal = probe_optimal(run.config, goal, steps, opt, formations)
    # The stability_formations reading; without TCS formations count moves, so it does not apply.
    fewest_only = None
    if is_tcs:
        fewest_only = bool(
            metrics.probe_is_optimal(goal, steps, opt, formations, timeout, "formations")
        )
    if optimal:
        cause = None
    elif not goal:
        cause = "cap"
    elif steps > opt:
        cause = "away" if away else "wall"
    else:
        cause = "formations"
    return {
        "steps": steps,
        "opt": opt,
        "formations": formations,
        "extra_formations": formations - fewest if is_tcs else 0,
        "clipped_moves": clipped,
        "away_moves": away,
        "optimal": optimal,
        "fewest_formations": fewest_only,
        "cause": cause,
    }


def replay(run: Run, seed_index: int, n_probes: int, key: int = 0) -> list[dict]:
    """`classify` of n_probes greedy probes (keys key, key + 1, ...) on the seed's frozen state."""
    return [
        classify(run, run.play(_probe_record, seed_index, key + k, mode=xcsf.PROBE))
        for k in range(n_probes)
    ]


def frozen_summary(probes: list[dict]) -> dict:
    """Shares and means over replayed probes (`replay`)."""
    n = len(probes)
    extra = [p["extra_formations"] for p in probes]
    values, counts = np.unique(extra, return_counts=True)
    return {
        "probes": n,
        "optimal": sum(p["optimal"] for p in probes) / n,
        "fewest_formations": (
            float("nan")
            if any(p["fewest_formations"] is None for p in probes)
            else sum(p["fewest_formations"] for p in probes) / n
        ),
        **{f"cause_{c}": sum(p["cause"] == c for p in probes) / n for c in CAUSES},
        "clipped_moves": float(np.mean([p["clipped_moves"] for p in probes])),
        "away_moves": float(np.mean([p["away_moves"] for p in probes])),
        "extra_formations": {int(v): int(c) for v, c in zip(values, counts, strict=True)},
    }


def recorded_summary(curves: dict, last: int) -> dict:
    """The run's own probes: optimal share over the last `last`, the longest optimal streak, and
    whether (and at which trial) the run has stabilised (SPEC 5.2)."""
    optimal = np.asarray(curves["probe_optimal"], bool)
    tts, stable = metrics.time_to_stability(optimal[None])
    tail = optimal[-last:]
    return {
        "probes": int(optimal.size),
        "optimal_last": float(tail.mean()) if tail.size else float("nan"),
        "last": int(tail.size),
        "longest_streak": int(metrics.longest_streak(optimal[None])[0]),
        "stabilised": bool(stable[0]),
        "time_to_stability": int(tts[0]) if stable[0] else -1,
    }


def follow(run: Run, n_trials: int, n_probes: int) -> list[list[float]]:
    """Continue `run` (in place) until each seed has ended n_trials more trials; after each of a
    seed's ended trials, its frozen policy's optimal share over n_probes replayed probes. A run
    that would finish first is extended (the trial schedule goes on as in a longer run)."""
    run.total_trials = max(run.total_trials, int(np.max(run.trials_done)) + n_trials)
    shares: list[list[float]] = [[] for _ in run.seeds]
    while min(len(s) for s in shares) < n_trials:
        for si in np.atleast_1d(run.advance()):
            si = int(si)
            if len(shares[si]) < n_trials:
                probes = replay(run, si, n_probes, FOLLOW_PROBE_KEY)
                shares[si].append(sum(p["optimal"] for p in probes) / n_probes)
    return shares


def follow_summary(shares: list[float]) -> dict:
    """How the frozen policy's optimal share moved over the followed trials."""
    h = np.asarray(shares, float)
    good = h >= 0.5
    return {
        "trials": int(h.size),
        "mean_share": float(h.mean()) if h.size else float("nan"),
        "all_optimal": float((h == 1).mean()) if h.size else float("nan"),
        "none_optimal": float((h == 0).mean()) if h.size else float("nan"),
        "crossings": int((np.diff(good) != 0).sum()),
        "shares": h.tolist(),
    }


def strip(shares: list[float]) -> str:
    """One character per followed trial: # all optimal, + at least half, . some, _ none."""
    return "".join("#" if s == 1 else "+" if s >= 0.5 else "." if s > 0 else "_" for s in shares)


def check_run(run: Run, path) -> None:
    if not run.probes or not isinstance(run.env_params, GridParams):
        raise ValueError(
            f"{path}: probe_policy needs a grid run with probes (env gridworld or "
            f"gridworld-small-step, probes on), got env {run.env_name!r} with probes={run.probes}"
        )


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("checkpoint", type=Path, help="a grid Run checkpoint (.ckpt) with probes")
    ap.add_argument("--probes", type=int, default=100, help="probes replayed per seed")
    ap.add_argument(
        "--follow", type=int, default=0, help="trials per seed to continue the run (0: skip)"
    )
    ap.add_argument(
        "--follow-probes", type=int, default=8, help="probes replayed after each followed trial"
    )
    ap.add_argument("--out", type=Path, help="JSON report (default: <checkpoint>.probes.json)")
    args = ap.parse_args(argv)
    require_at_least("--probes", args.probes, 1)
    require_at_least("--follow", args.follow, 0)
    require_at_least("--follow-probes", args.follow_probes, 1)
    if not args.checkpoint.is_file():
        raise ValueError(f"checkpoint {args.checkpoint} does not exist")
    run = Run.load(args.checkpoint)
    check_run(run, args.checkpoint)
    report = []
    for si, seed in enumerate(run.seeds):
        report.append(
            {
                "seed": int(seed),
                "trials_done": int(run.trials_done[si]),
                "frozen": frozen_summary(replay(run, si, args.probes)),
                "recorded": recorded_summary(run.curves[si], args.probes),
            }
        )
    if args.follow:
        for r, shares in zip(report, follow(run, args.follow, args.follow_probes), strict=True):
            r["follow"] = follow_summary(shares)
    print(f"{args.checkpoint}: {run.env_name}, {run.config.net}, tcs={run.config.tcs}")
    header = ["seed", "trials", "optimal", "fewest [M]", *CAUSES, "clipped/probe", "away/probe"]
    header.append("recorded")
    rows = []
    for r in report:
        f, rec = r["frozen"], r["recorded"]
        rows.append(
            [
                str(r["seed"]),
                str(r["trials_done"]),
                f"{f['optimal']:.0%}",
                f"{f['fewest_formations']:.0%}" if np.isfinite(f["fewest_formations"]) else "n/a",
                *(f"{f['cause_' + c]:.0%}" for c in CAUSES),
                f"{f['clipped_moves']:.2f}",
                f"{f['away_moves']:.2f}",
                f"{rec['optimal_last']:.0%} of last {rec['last']}, streak {rec['longest_streak']}",
            ]
        )
    print(f"frozen policy over {args.probes} replayed probes per seed:")
    print(format_table(header, rows))
    for r in report if args.follow else []:
        fo = r["follow"]
        print(
            f"seed {r['seed']}, {fo['trials']} more trials, share over {args.follow_probes} "
            f"probes after each: {strip(fo['shares'])}\n  mean {fo['mean_share']:.2f}, all "
            f"optimal after {fo['all_optimal']:.0%} of trials, none after "
            f"{fo['none_optimal']:.0%}, {fo['crossings']} crossings of 50%"
        )
    out = args.out or args.checkpoint.with_suffix(".probes.json")
    write_json(
        out,
        {
            "checkpoint": str(args.checkpoint),
            "probes": args.probes,
            "follow": args.follow,
            "follow_probes": args.follow_probes,
            "seeds": report,
        },
    )
    print(f"report: {out}")
    return report


if __name__ == "__main__":
    main(sys.argv[1:])
