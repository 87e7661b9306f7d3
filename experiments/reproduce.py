"""Run every experiment of the paper in turn, then write REPORT.md with the tables and figures.

    python -m experiments.reproduce --quick          # every script's --quick profile
    python -m experiments.reproduce --paper          # the paper's profiles (days on 2 CPU cores)
    python -m experiments.reproduce --quick --only grid_nxcsf --only grid_qlearning
    python -m experiments.reproduce --from-results results/paper --readme README.md

Each experiment writes its results to `<out>/<name>/` (default out: results/reproduce-<profile>).
The scripts skip configurations they finished earlier and resume an interrupted one from its
checkpoint, so rerunning this command picks up where it stopped. A script that is not importable
yet (the experiment is still being written) is skipped with a note; one that fails is reported and
the others still run. Then `<out>/REPORT.md` gets each experiment's table (our mean ± std and
p-value beside the paper's), its figures as PNGs under `<out>/figures/` (drawn by jaxlcs.plots,
the notebooks' module), the machine, the commands and the wall times.

`--from-results FOLDER` runs nothing: it rebuilds every table and figure of the paper from the
seed records `experiments.campaign` wrote under FOLDER (`experiments.paper_report`), into
`<out>/REPORT.md` (out: FOLDER unless --out), and with `--readme README.md` the README's results
table.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import importlib
import sys
import time
import traceback
from pathlib import Path

from tqdm import tqdm

from experiments.common import machine_info
from jaxlcs import plots


@dataclasses.dataclass(frozen=True)
class Experiment:
    """One script of experiments/ as the report runs and shows it.

    figures: "panels" (the paper's four per configuration) or "steps" (steps to goal only, for
    runs without a population); optimum: panel (a)'s dashed line, one number or one per config;
    pvalues: whether the table tests the two configurations against each other.
    """

    name: str
    title: str
    quick_args: tuple[str, ...] = ()
    paper_args: tuple[str, ...] = ()
    figures: str = "panels"
    optimum: float | dict | None = None
    pvalues: bool = True

    @property
    def module(self) -> str:
        return f"experiments.{self.name}"

    def argv(self, profile: str, folder: Path, progress: bool) -> list[str]:
        extra = self.paper_args if profile == "paper" else self.quick_args
        return [
            f"--{profile}",
            *extra,
            "--out",
            str(folder),
            *([] if progress else ["--no-progress"]),
        ]


EXPERIMENTS: tuple[Experiment, ...] = (
    Experiment(
        "grid_qlearning",
        "Tabular Q-learning on the grid world (Sect. 6 and 8.2)",
        paper_args=("--sweep-alpha",),
        figures="steps",
        pvalues=False,
    ),
    Experiment("grid_nxcsf", "Table 1: spiking vs MLP N-XCSF on the grid world", optimum=18.6),
    Experiment("grid_tcs", "Table 2: spiking vs MLP TCS on the grid world"),
    Experiment(
        "grid_tcs_small_step",
        "Table 3: spiking TCS at grid steps 0.05 and 0.005",
        optimum={"step0.005": 1.5},
    ),
    Experiment("mountain_car", "Mountain car, spiking TCS (Sect. 8.3)", optimum=1),
    Experiment("khepera", "Khepera II robot, spiking TCS (Sect. 9)"),
)


@dataclasses.dataclass
class Outcome:
    experiment: Experiment
    command: str
    folder: Path
    status: str  # "ran", "skipped" or "failed"
    note: str = ""
    wall_time_s: float = 0.0


def run_one(exp: Experiment, profile: str, out: Path, progress: bool) -> Outcome:
    """Import and run one experiment script's main; never raises for the script's own errors."""
    folder = out / exp.name
    argv = exp.argv(profile, folder, progress)
    outcome = Outcome(exp, f"python -m {exp.module} {' '.join(argv)}", folder, "ran")
    try:
        module = importlib.import_module(exp.module)
    except ImportError as e:
        outcome.status, outcome.note = "skipped", f"{exp.module} is not importable yet ({e})"
        print(f"{exp.name}: skipped: {outcome.note}")
        return outcome
    start = time.perf_counter()
    try:
        module.main(argv)
    except (Exception, SystemExit) as e:  # argparse exits; the other experiments still run
        traceback.print_exc()
        outcome.status, outcome.note = "failed", f"{type(e).__name__}: {e}"
        print(f"{exp.name}: failed: {outcome.note}")
    outcome.wall_time_s = time.perf_counter() - start
    return outcome


def duration(seconds: float) -> str:
    minutes, s = divmod(round(seconds), 60)
    h, m = divmod(minutes, 60)
    return f"{h} h {m} min" if h else (f"{m} min {s} s" if m else f"{s} s")


def section(o: Outcome, out: Path) -> list[str]:
    """The report's part for one experiment: command, overview, table and figures."""
    lines = [f"## {o.experiment.title}", "", f"`{o.command}`", ""]
    if o.status != "ran":
        lines += [f"**{o.status}**: {o.note}", ""]
    try:
        exp = plots.load_experiment(o.folder)
    except FileNotFoundError as e:
        return [*lines, f"No results: {e}", ""]
    paper = plots.paper_numbers(o.experiment.name, exp.summary)
    table = plots.comparison_table(exp.summary, paper, pvalues=o.experiment.pvalues)
    lines += [
        f"Results in `{exp.folder}` ({exp.summary.get('profile', '?')} profile).",
        "",
        plots.overview(exp).markdown(),
        "",
        "Ours: mean ± std over seeds (stability over the seeds that stabilised)"
        + (
            "; p: Student's t-test between the two configurations, as in the paper."
            if o.experiment.pvalues
            else "."
        ),
        "",
        table.markdown(),
        "",
    ]
    if o.experiment.figures == "steps":
        figs = {n: plots.steps_figure(exp.curves[n], f"{exp.name}: {n}") for n in exp.configs}
    else:
        figs = plots.panel_figures(exp, o.experiment.optimum)
    for name, fig in figs.items():
        path = plots.save(fig, out / "figures" / f"{o.experiment.name}-{name}.png")
        lines += [f"![{o.experiment.name} {name}]({path.relative_to(out).as_posix()})", ""]
    return lines


def write_report(out: Path, profile: str, outcomes: list[Outcome], wall_time_s: float) -> Path:
    machine = [[k, str(v)] for k, v in machine_info().items() if k != "command"]
    commands = [
        [o.experiment.name, f"`{o.command}`", o.status, o.note, duration(o.wall_time_s)]
        for o in outcomes
    ]
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    lines = [
        f"# Reproduction report ({profile} profile)",
        "",
        f"Written {when} by `python -m experiments.reproduce --{profile}`. Wall time of this "
        f"invocation: {duration(wall_time_s)} (configurations finished by an earlier invocation "
        "are skipped by their scripts and count only in the per-configuration wall times).",
        "",
        "## Machine",
        "",
        plots.Table(["what", "value"], machine).markdown(),
        "",
        "## Commands",
        "",
        plots.Table(["experiment", "command", "status", "note", "wall time"], commands).markdown(),
        "",
    ]
    for o in outcomes:
        lines += section(o, out)
    path = out / "REPORT.md"
    path.write_text("\n".join(lines))
    return path


def main(argv: list[str] | None = None) -> list[Outcome]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    prof = ap.add_mutually_exclusive_group()
    prof.add_argument("--quick", action="store_true", help="every script's --quick (default)")
    prof.add_argument("--paper", action="store_true", help="every script's --paper")
    ap.add_argument("--out", type=Path, help="report and results folder")
    ap.add_argument("--only", action="append", metavar="NAME", help="run only these (repeatable)")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--from-results",
        type=Path,
        dest="from_results",
        metavar="FOLDER",
        help="run nothing: the tables and figures from the campaign's seed records in FOLDER",
    )
    ap.add_argument(
        "--readme", type=Path, help="with --from-results: the README whose results block to fill"
    )
    args = ap.parse_args(argv)
    if args.from_results is not None:
        if args.quick or args.paper or args.only:
            ap.error("--from-results runs nothing: leave out --quick, --paper and --only")
        from experiments import paper_report

        command = " ".join(["python -m experiments.reproduce", *(argv or sys.argv[1:])])
        report = paper_report.write(args.from_results, args.out, args.readme, command)
        print(f"report: {report}")
        return []
    if args.readme is not None:
        ap.error("--readme goes with --from-results")
    profile = "paper" if args.paper else "quick"
    out = args.out or Path("results") / f"reproduce-{profile}"
    out.mkdir(parents=True, exist_ok=True)
    known = {e.name for e in EXPERIMENTS}
    if args.only and not set(args.only) <= known:
        ap.error(f"--only takes {sorted(known)}, got {args.only}")
    chosen = [e for e in EXPERIMENTS if not args.only or e.name in args.only]
    start = time.perf_counter()
    outcomes = []
    bar = tqdm(chosen, desc="reproduce", unit="experiment", disable=args.no_progress)
    for exp in bar:
        bar.set_postfix_str(exp.name)
        outcomes.append(run_one(exp, profile, out, not args.no_progress))
    bar.close()
    report = write_report(out, profile, outcomes, time.perf_counter() - start)
    for o in outcomes:
        print(f"{o.experiment.name:22s} {o.status:8s} {duration(o.wall_time_s):>12s}  {o.note}")
    print(f"report: {report}")
    return outcomes


if __name__ == "__main__":
    sys.exit(int(any(o.status == "failed" for o in main(sys.argv[1:]))))
