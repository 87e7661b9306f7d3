"""Where a TCS run's [M] formations come from, window by window: the run's snapshots
(`--snapshot-every K`, `<out>/snapshots/<name>.trial<N>.ckpt`) read in trial order.

    python -m experiments.analysis.snapshots \\
        results/khepera-n3000-snn-reverse-turn0.5-seed2-snapshots
    python -m experiments.analysis.snapshots <out>/snapshots --name snn --json windows.json

Under TCS an exploit trial forms one [M] at its start and one more after every drop of the set in
control (SPEC 4.5-4.7), so its formations are 1 + its drops, and the drops have four reasons:
forced (on Khepera a bump ends the set, SPEC 5.5), the timeout, no member matching, and the
roulette picking a member of [D]. The run counts each reason over its exploit trials
(`exploit_drop_*` counters); the difference of two snapshots' counters is the window's. Per
window between consecutive snapshots (the first from trial 0) and per seed, the table gives:

- the window's exploit trials, their mean [M] formations and mean steps (the curves);
- per exploit trial, the drops of each reason, the continues that split the set ([D] left it,
  SPEC 4.7) and the action switches (SPEC 4.8);
- the population at the window's end (the last statistics record in its snapshot): μ, connected
  hidden neurons, macroclassifiers.

Formations = 1 + the four drops, trial for trial, so the columns decompose a rise or fall of the [M]
curve. (Runs since the drop curves were added also record each trial's drops, `exploit_drop_forced`
etc., for `experiments.analysis.blocks` and `experiments.analysis.compare_trials --column`; the
snapshots give the same per window for runs from before, and the population beside it.) A window's
figures are those of the seed's own trials in it. With several seeds, a snapshot is saved once the
slowest has finished trial N, and the others may be a trial or two on, or part-way through a trial
whose drops the counters already hold: for them 1 + the drops may exceed the formations by that
partial trial's.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path

import numpy as np

from experiments.analysis.blocks import state_at
from experiments.common import format_table, read_checkpoint, write_json
from jaxlcs import tcs

COUNTED = (*tcs.DROPS, "continue_split", "action_switches")
SNAPSHOT_FILE = re.compile(r"^(?P<name>.+)\.trial(?P<trials>\d+)\.ckpt$")


def snapshot_files(folder: Path, name: str | None = None) -> tuple[str, list[tuple[int, Path]]]:
    """The configuration's name and its snapshots [(trials, path)] in trial order, from a
    snapshots folder or a results folder holding `snapshots/`; a `ValueError` says what is
    missing or which names there are to choose from."""
    if (folder / "snapshots").is_dir():
        folder = folder / "snapshots"
    if not folder.is_dir():
        raise ValueError(f"snapshots folder {folder} does not exist")
    found: dict[str, list[tuple[int, Path]]] = {}
    for p in folder.iterdir():
        m = SNAPSHOT_FILE.match(p.name)
        if m:
            found.setdefault(m["name"], []).append((int(m["trials"]), p))
    if not found:
        raise ValueError(f"{folder} holds no snapshots (<name>.trial<N>.ckpt)")
    if name is None:
        if len(found) > 1:
            raise ValueError(f"{folder} holds snapshots of {sorted(found)}; pick one with --name")
        (name,) = found
    if name not in found:
        raise ValueError(f"{folder} holds no snapshots of {name!r}; it has {sorted(found)}")
    return name, sorted(found[name])


def windows(snapshots: list[tuple[int, dict]]) -> dict[int, list[dict]]:
    """{seed: one row per window} from [(trials, checkpoint dict)] in trial order."""
    first = snapshots[0][1]
    if not first["config"].tcs:
        raise ValueError("the snapshots are of a run without TCS, which forms no action sets")
    seeds = [int(s) for s in first["seeds"]]
    out: dict[int, list[dict]] = {s: [] for s in seeds}
    prev_counts = {k: np.zeros(len(seeds), np.int64) for k in COUNTED}
    prev_exploit = np.zeros(len(seeds), int)
    prev_ee = np.zeros(len(seeds), int)
    for trials, blob in snapshots:
        if [int(s) for s in blob["seeds"]] != seeds:
            raise ValueError(f"snapshot of trial {trials} holds seeds {blob['seeds']}, not {seeds}")
        counts = {k: np.asarray(blob["counters"][f"exploit_{k}"], np.int64) for k in COUNTED}
        for i, seed in enumerate(seeds):
            c = blob["curves"][i]
            forms = np.asarray(c["exploit_formations"], float)
            steps = np.asarray(c["exploit_steps"], float)
            lo, hi = prev_exploit[i], forms.size
            n = hi - lo
            row = {
                "trials": [int(prev_ee[i]), int(blob["ee_done"][i])],
                "exploit_trials": [int(lo), int(hi)],
                "formations": float(forms[lo:hi].mean()) if n else np.nan,
                "steps": float(steps[lo:hi].mean()) if n else np.nan,
            }
            for k in COUNTED:
                row[k] = float(counts[k][i] - prev_counts[k][i]) / n if n else np.nan
            row.update(state_at(c, int(blob["ee_done"][i])))
            out[seed].append(row)
            prev_exploit[i], prev_ee[i] = hi, int(blob["ee_done"][i])
        prev_counts = counts
    return out


def _fmt(x: float) -> str:
    return "n/a" if not np.isfinite(x) else f"{x:.4g}" if abs(x) < 1000 else f"{x:.0f}"


COLUMNS = [
    ("trials", lambda r: f"{r['trials'][0]}-{r['trials'][1]}"),
    ("exploit", lambda r: f"{r['exploit_trials'][1] - r['exploit_trials'][0]}"),
    ("[M]", lambda r: _fmt(r["formations"])),
    ("steps", lambda r: _fmt(r["steps"])),
    ("forced", lambda r: _fmt(r["drop_forced"])),
    ("timeout", lambda r: _fmt(r["drop_timeout"])),
    ("none match", lambda r: _fmt(r["drop_none_match"])),
    ("roulette", lambda r: _fmt(r["drop_roulette"])),
    ("split", lambda r: _fmt(r["continue_split"])),
    ("switches", lambda r: _fmt(r["action_switches"])),
    ("μ", lambda r: _fmt(r["mu"])),
    ("neurons", lambda r: _fmt(r["connected"])),
    ("macro", lambda r: _fmt(r["macroclassifiers"])),
]


def report(name: str, per_seed: dict[int, list[dict]]) -> str:
    lines = [
        f"{name}: per window of trials, per exploit trial: [M] formations = 1 + drops (forced, "
        "timeout, none match, roulette); split continues; action switches"
    ]
    for seed, rows in per_seed.items():
        lines.append(f"seed {seed}: {len(rows)} windows")
        lines.append(
            format_table([h for h, _ in COLUMNS], [[f(r) for _, f in COLUMNS] for r in rows])
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("folder", type=Path, help="a snapshots folder or the results folder above it")
    ap.add_argument("--name", help="the configuration, where the folder holds several")
    ap.add_argument("--json", type=Path, help="also write the rows to this file")
    args = ap.parse_args(argv)
    name, files = snapshot_files(args.folder, args.name)
    per_seed = windows([(t, read_checkpoint(p)) for t, p in files])
    print(report(name, per_seed))
    out = {
        "name": name,
        "snapshots": [str(p) for _, p in files],
        "seeds": {str(s): rows for s, rows in per_seed.items()},
    }
    if args.json:
        write_json(args.json, out)
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
