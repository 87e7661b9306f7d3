"""Continue a saved run from one of its snapshots (or any checkpoint) under changed settings: an
intervention at trial N on the very population the run had there.

    python -m experiments.analysis.branch results/<run>/snapshots/<name>.trial200.ckpt \\
        --set theta_ga=inf --out results/<run>-noga-from200

`--set FIELD=VALUE` (repeatable) changes one of `runner.REPLAY_FIELDS`, the settings that keep
the saved state's shapes (e.g. `theta_ga=inf`: no GA from the branch point on, so the
population's networks stay as they are while their predictions and fitness go on learning;
`phi=0`: eq. 7 without its global discount; `mu_max=0.05`). The branch runs the saved run's
remaining trials with the same seeds and random streams, so the original run, continued from the
same checkpoint without changes, is its control (continuing a snapshot gives the uninterrupted
run, `tests/jaxlcs/test_runner.py`).

It writes `<out>/<name>.ckpt` (checkpointed every five minutes; the same command resumes it),
`<out>/<name>_curves.npz` when done (the drivers' format, so `experiments.analysis.blocks`,
`experiments.analysis.compare_trials` and `experiments.analysis.snapshots` read the folder as
any run's), and
`<out>/branch.json`: the source, the trial it branched at, the changes and the wall time. The
curves hold the whole run, the source's trials before the branch included. `--snapshot-every K`
keeps snapshots as the experiments' flag does, from the first multiple of K past the branch.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

from experiments.analysis.snapshots import SNAPSHOT_FILE
from experiments.common import checkpoint_name, require_at_least, write_json
from experiments.driver import save_curves
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import REPLAY_FIELDS, Run

CHECKPOINT_EVERY = 300.0  # seconds


def parse_change(text: str) -> tuple[str, object]:
    """'FIELD=VALUE' -> (field, value typed as the config field's default); ValueError naming
    the field and what is allowed."""
    field, sep, raw = text.partition("=")
    field = field.strip()
    if not sep or not field:
        raise ValueError(f"--set takes FIELD=VALUE, got {text!r}")
    if field not in REPLAY_FIELDS:
        raise ValueError(f"--set {field}: only {', '.join(REPLAY_FIELDS)} can change in a branch")
    default = {f.name: f.default for f in dataclasses.fields(XCSFConfig)}[field]
    raw = raw.strip()
    try:
        if isinstance(default, int):
            return field, int(raw)
        if isinstance(default, float):
            value = float(raw)
            if math.isnan(value):
                raise ValueError
            return field, value
    except ValueError:
        kind = {int: "an integer", float: "a number"}[type(default)]
        raise ValueError(f"--set {field}: {raw!r} is not {kind}") from None
    return field, raw


def config_name(source: Path) -> str:
    """The configuration's name from `<name>.trial<N>.ckpt`, `<name>.final.ckpt` or
    `<name>.ckpt`."""
    m = SNAPSHOT_FILE.match(source.name)
    if m:
        return m["name"]
    return checkpoint_name(source)


def branch(
    source: Path,
    changes: dict,
    out: Path,
    progress: bool = True,
    checkpoint_every: float = CHECKPOINT_EVERY,
    snapshot_every: int | None = None,
) -> dict:
    """Run `source`'s remaining trials under `changes` into `out` (resuming `out`'s checkpoint
    when it holds this branch); returns branch.json's record."""
    if not source.is_file():
        raise ValueError(f"checkpoint {source} does not exist")
    if not changes:
        raise ValueError("a branch needs at least one --set FIELD=VALUE (else it is the run)")
    name = config_name(source)
    ckpt, record_path = out / f"{name}.ckpt", out / "branch.json"
    record = {"source": str(source), "changes": changes}
    if ckpt.is_file():
        saved = json.loads(record_path.read_text()) if record_path.is_file() else {}
        if {k: saved.get(k) for k in record} != record:
            raise ValueError(
                f"{out} holds another branch ({saved.get('source')}, {saved.get('changes')}); "
                "give another --out"
            )
        run = Run.load(ckpt)  # the changes are in its saved config
        record = saved
    else:
        run = Run.load(source, changes)
        record["branched_at_trial"] = int(run.ee_done.min())
        out.mkdir(parents=True, exist_ok=True)
        write_json(record_path, record)
    results = run.run(
        progress=progress,
        checkpoint=ckpt,
        checkpoint_every=checkpoint_every,
        desc=f"{name} branch",
        snapshot_every=snapshot_every,
        snapshot_dir=None if snapshot_every is None else out / "snapshots",
        snapshot_name=name,
    )
    save_curves(out / f"{name}_curves.npz", results)
    record["wall_time"] = run.wall_time
    record["config"] = dataclasses.asdict(run.config)
    write_json(record_path, record)
    return record


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("source", type=Path, help="a snapshot or checkpoint of the run to branch")
    ap.add_argument(
        "--set",
        dest="changes",
        action="append",
        default=[],
        metavar="FIELD=VALUE",
        help=f"a changed setting, one of {', '.join(REPLAY_FIELDS)} (repeatable)",
    )
    ap.add_argument("--out", type=Path, required=True, help="the branch's results folder")
    ap.add_argument(
        "--snapshot-every",
        type=int,
        metavar="K",
        help="also keep the branch's checkpoint at every K explore + exploit trials, in "
        "<out>/snapshots/<name>.trial<N>.ckpt (for experiments.analysis.snapshots)",
    )
    ap.add_argument("--no-progress", action="store_true")
    args = ap.parse_args(argv)
    if args.snapshot_every is not None:
        require_at_least("--snapshot-every", args.snapshot_every, 1)
    changes = dict(parse_change(c) for c in args.changes)
    record = branch(
        args.source,
        changes,
        args.out,
        progress=not args.no_progress,
        snapshot_every=args.snapshot_every,
    )
    print(
        f"branch of {record['source']} at trial {record['branched_at_trial']} with "
        f"{record['changes']}: {record['wall_time']:.0f} s; {args.out}"
    )
    return record


if __name__ == "__main__":
    main(sys.argv[1:])
