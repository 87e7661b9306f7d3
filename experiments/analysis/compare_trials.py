"""Runs' per-trial figures side by side over windows of exploit trials, with Mann-Whitney U tests:
for runs of one seed each, which a t-test over seeds (`experiments.analysis.compare`) cannot
compare (the Khepera runs), and for a run against a hand-written policy's floor on the same world.

    python -m experiments.analysis.compare_trials results/khepera-rt-seed2 \\
        results/khepera-rt-mumax-seed2 --windows 50:125,200:250,0:end --within 11
    python -m experiments.analysis.compare_trials results/khepera-rt-mumax-seed2 \\
        --floor forward,reactive

Each run is what `experiments.analysis.blocks` reads: a results folder, `FOLDER:NAME`, or a `.ckpt`
file (a run still going compares on the trials its checkpoint holds). `--column` is the per-trial
curve compared, `exploit_formations` ([M] formations per exploit trial, the TCS steps-to-goal, SPEC
4.10) unless told. Per window `lo:hi` (exploit trials lo .. hi-1; `hi` may be `end`), per seed of
the first run, the table gives each run's trials in it (the n, mean and median, and with `--within
F` the share at most F), and the two-sided Mann-Whitney U p (`scipy.stats.mannwhitneyu` with its
defaults) of the first run's trials against each other's. The second run's seed is the one at the
same position. A window is cut to the longest run's trials (and left out past them); a shorter run
gives what it has in it.

`--floor P,...` adds `experiments.khepera.reference_report`s of those policies (`forward`,
`reactive`, `random-set`, ...; `REFERENCE_POLICIES`) over `--floor-trials` fresh starts, on the
first run's Khepera params and TCS timeout read from its checkpoint, as further columns compared
with every window (a floor does not learn, so all its trials count). Two floors of 24 starts took
9 min on the 2-core CPU box beside four other runs (2026-12-21). `--json PATH` also writes the
rows to a file.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from scipy import stats

from experiments.analysis import blocks
from experiments.common import format_table, read_checkpoint, require_at_least, write_json

DEFAULT_COLUMN = "exploit_formations"


def parse_windows(text: str) -> list[tuple[int, int | None]]:
    """`lo:hi,...` as (lo, hi) pairs, hi None for `end`; a `ValueError` names a bad one."""
    out = []
    for part in text.split(","):
        lo, sep, hi = part.strip().partition(":")
        try:
            if not sep:
                raise ValueError
            lo_i = int(lo)
            hi_i = None if hi == "end" else int(hi)
        except ValueError:
            raise ValueError(
                f"--windows: {part!r} is not lo:hi (integers, hi may be end)"
            ) from None
        if lo_i < 0 or (hi_i is not None and hi_i <= lo_i):
            raise ValueError(f"--windows: {part!r} needs 0 <= lo < hi")
        out.append((lo_i, hi_i))
    return out


def trials_of(curves: dict, column: str, label: str) -> np.ndarray:
    """One seed's per-trial `column` as floats; a `ValueError` names the columns it has."""
    if column not in curves:
        have = sorted(k for k, v in curves.items() if np.ndim(v) == 1)
        raise ValueError(f"{label} has no per-trial column {column!r}; it has {have}")
    return np.asarray(curves[column], float)


def summarise(values: np.ndarray, within: int | None) -> dict:
    row = {"n": int(values.size)}
    if values.size:
        row.update(mean=float(values.mean()), median=float(np.median(values)))
        if within is not None:
            row["within"] = float(np.mean(values <= within))
    return row


def mann_whitney(a: np.ndarray, b: np.ndarray) -> float | None:
    """Two-sided Mann-Whitney U p of a against b (scipy's defaults); None if either is empty."""
    if a.size == 0 or b.size == 0:
        return None
    return float(stats.mannwhitneyu(a, b, alternative="two-sided").pvalue)


def checkpoint_of(run: dict) -> Path:
    """The checkpoint beside a run `blocks.load` read (its own file when it read one)."""
    source = Path(run["source"])
    if source.name.endswith(".ckpt"):
        return source
    for path in (
        source.parent / f"{run['name']}.final.ckpt",
        source.parent / f"{run['name']}.ckpt",
    ):
        if path.is_file():
            return path
    raise ValueError(f"--floor needs {run['label']}'s checkpoint beside {source}; none found")


def floor_trials(run: dict, policies: list[str], n_trials: int, column: str) -> dict:
    """{policy: its per-trial figures}: a `reference_report` on the run's params and timeout."""
    from experiments import khepera  # the MJX world: only when a floor is asked for

    for p in policies:
        if p not in khepera.REFERENCE_POLICIES:
            raise ValueError(f"--floor: {p!r} is not one of {khepera.REFERENCE_POLICIES}")
    key = {"exploit_formations": "formations", "exploit_steps": "periods"}.get(column)
    if key is None:
        raise ValueError(f"--floor compares exploit_formations or exploit_steps, not {column!r}")
    blob = read_checkpoint(checkpoint_of(run))
    if blob["env"] != "khepera":
        raise ValueError(
            f"--floor: the floors are Khepera policies; {run['label']} ran on {blob['env']!r}"
        )
    config = blob["config"]
    if not config.tcs:  # the floors count [M] formations of the TCS timeout (khepera --reference)
        raise ValueError(
            f"--floor: the floors are TCS [M] formations; {run['label']} ran without TCS"
        )
    out = {}
    for p in policies:
        report = khepera.reference_report(
            blob["env_params"], n_trials, int(config.timeout), policy=p
        )
        out[p] = np.asarray(report[key], float)
    return out


def compare_windows(
    runs: list[dict],
    column: str,
    windows: list[tuple[int, int | None]],
    within: int | None,
    floors: dict[str, np.ndarray],
) -> list[dict]:
    """One row per seed of the first run and window: each run's and floor's summary, and the p of
    the first run's trials against each of the others'."""
    first, others = runs[0], runs[1:]
    rows = []
    for i, (seed, curves) in enumerate(zip(first["seeds"], first["curves"], strict=True)):
        base = trials_of(curves, column, first["label"])
        paired = []
        for r in others:
            if i >= len(r["curves"]):
                raise ValueError(
                    f"{r['label']} has {len(r['curves'])} seeds; {first['label']} more"
                )
            paired.append((r, trials_of(r["curves"][i], column, r["label"])))
        longest = max([base.size] + [v.size for _, v in paired])
        for lo, hi in windows:
            end = longest if hi is None else min(hi, longest)
            if end <= lo:
                continue  # no run has trials there
            a = base[lo:end]
            row = {"seed": int(seed), "window": [lo, end], "runs": [summarise(a, within)]}
            row["p"] = []
            for r, values in paired:
                b = values[lo:end]
                row["runs"].append(summarise(b, within) | {"seed": int(r["seeds"][i])})
                row["p"].append(mann_whitney(a, b))
            row["floors"] = {p: summarise(v, within) for p, v in floors.items()}
            row["floor_p"] = {p: mann_whitney(a, v) for p, v in floors.items()}
            rows.append(row)
    return rows


def _num(value, digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}g}"


def _cell(summary: dict, within: int | None) -> str:
    if not summary["n"]:
        return "n 0"
    text = f"n {summary['n']}, {_num(summary['mean'])} ({_num(summary['median'])})"
    return text + (f", {summary['within']:.0%} <= {within}" if within is not None else "")


def report(runs: list[dict], column: str, rows: list[dict], within: int | None) -> str:
    """The printed table: per row, each run's and floor's n, mean (median), and p against the
    first run."""
    lines = [f"{column}, per window of exploit trials: n, mean (median); p: Mann-Whitney U "
             f"against the first run"]  # fmt: skip
    for k, r in enumerate(runs):
        lines.append(f"  run {k}: {r['label']} ({r['name']}, from {r['source']})")
    floors = list(rows[0]["floors"]) if rows else []
    header = ["seed", "exploit trials", "run 0"]
    for k in range(1, len(runs)):
        header += [f"run {k}", "p"]
    for p in floors:
        header += [f"floor {p}", "p"]
    table = []
    for row in rows:
        line = [str(row["seed"]), f"{row['window'][0]}-{row['window'][1] - 1}"]
        line.append(_cell(row["runs"][0], within))
        for summary, p in zip(row["runs"][1:], row["p"], strict=True):
            line += [_cell(summary, within), _num(p, 2)]
        for name in floors:
            line += [_cell(row["floors"][name], within), _num(row["floor_p"][name], 2)]
        table.append(line)
    lines.append(format_table(header, table))
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("runs", nargs="+", help="FOLDER, FOLDER:NAME or a .ckpt file; the first is "
                    "compared with each of the others")  # fmt: skip
    ap.add_argument("--column", default=DEFAULT_COLUMN, help=f"default {DEFAULT_COLUMN}")
    ap.add_argument(
        "--windows", default="0:end", help="lo:hi,... of exploit trials (default 0:end)"
    )
    ap.add_argument("--within", type=int, help="also give the share of trials at most this")
    ap.add_argument(
        "--floor", default="", help="reference policies to compare with, comma-separated"
    )
    ap.add_argument("--floor-trials", type=int, default=24, help="starts per floor (default 24)")
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    args = ap.parse_args(argv)
    windows = parse_windows(args.windows)
    if args.within is not None:
        require_at_least("--within", args.within, 0)
    require_at_least("--floor-trials", args.floor_trials, 1)
    policies = [p.strip() for p in args.floor.split(",") if p.strip()]
    if len(args.runs) < 2 and not policies:
        raise ValueError("give a second run or --floor to compare the first with")
    runs = [blocks.load(arg) for arg in args.runs]
    floors = floor_trials(runs[0], policies, args.floor_trials, args.column) if policies else {}
    rows = compare_windows(runs, args.column, windows, args.within, floors)
    print(report(runs, args.column, rows, args.within))
    out = {
        "runs": [{k: r[k] for k in ("label", "name", "source", "seeds")} for r in runs],
        "column": args.column,
        "within": args.within,
        "floor_trials": args.floor_trials if policies else None,
        "floors": {p: v.tolist() for p, v in floors.items()},
        "rows": rows,
    }
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
