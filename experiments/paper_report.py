"""The paper's tables and figures rebuilt from the campaign's seed records alone, in seconds.

    python -m experiments.reproduce --from-results results/paper
    python -m experiments.reproduce --from-results results/paper --readme README.md

Reads every `<root>/<table>/<column>/seed<k>.npz` that `experiments.campaign` wrote (a column
without records, or whose `same_as` twin has them, reads its twin's: table3/step0.05 is
table2/snn), and writes `<out>/REPORT.md` (out: the records' folder unless --out) with, per
table: where its records come from (seeds, commits, wall time, machines, and how they differ
from the paper's settings as the campaign runs them now), ours beside the paper's numbers with
the seeds behind each cell ("not run" where there are none), the two-sample Student t-test
between the two columns the paper compares (unstabilised seeds dropped, `jaxlcs.metrics.ttest`)
beside the paper's p, a verdict per paper number (the paper's mean inside or outside the 95%
confidence interval of our mean), and the paper's figure panels (a)-(d) of each column drawn by
`jaxlcs.plots` from the [S, T] curves (Q-learning: steps to goal). The Table columns are
computed by `experiments.driver.summarise_config` (`per_seed_metrics`) on the records, the
Q-learner's by `experiments.grid_qlearning.summarise_result`, as the scripts compute them.

With `--readme README.md` the text between `<!-- results:begin -->` and `<!-- results:end -->`
in that file is replaced by a compact table of ours beside the paper's with the seeds of each
row.
"""

from __future__ import annotations

import dataclasses
import datetime
import math
import warnings
from pathlib import Path

from scipy import stats

from experiments import campaign, driver, reproduce
from jaxlcs import metrics, plots
from jaxlcs.results import Results

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
README_METRICS = ("stability", "mutation", "neurons", "connectivity", "macroclassifiers")
CONFIDENCE = 0.95
# What the Q-learning rows show (`experiments.grid_qlearning.summarise_result`'s keys).
QLEARNING_ROWS = (
    "stability",
    "stability_unjittered_explore",
    "stability_exact",
    "final_exploit_steps",
    "final_optimal_steps",
    "final_probe_optimal_rate",
)


@dataclasses.dataclass
class ColumnRecords:
    """One column's records: `results` (None: no record), the folder they were read from
    (`source`: "table2/snn" for a column that reads its twin's) and each metric's
    `metrics.summarise` dict over the seeds."""

    table: str
    column: str
    source: str
    results: Results | None
    metrics: dict[str, dict]
    differences: list[str]
    metas: list[dict] = dataclasses.field(default_factory=list)  # each record's meta

    @property
    def n_seeds(self) -> int:
        return 0 if self.results is None else len(self.results)


@dataclasses.dataclass
class Row:
    """One metric of a table: ours (a summarise dict, None: not run) and the paper's value per
    column, and the t-test p-values (ours None where the table compares no two columns)."""

    metric: str
    ours: dict[str, dict | None]
    paper: dict[str, object]
    p_ours: float | None
    p_paper: object


@dataclasses.dataclass
class TableReport:
    table: campaign.Table
    columns: dict[str, ColumnRecords]
    rows: list[Row]

    @property
    def n_records(self) -> int:
        return sum(c.n_seeds for c in self.columns.values() if c.source == self.key(c))

    @staticmethod
    def key(c: ColumnRecords) -> str:
        return f"{c.table}/{c.column}"


# ------------------------------------------------------------------------------ loading


def load_column(root: Path, table: str, column: str) -> tuple[Results | None, str, list[dict]]:
    """The records of a column joined into one Results (None if there are none), the
    "table/column" whose folder held them and each record's meta. Records that do not load,
    belong to another column or were run with different settings raise ValueError naming the
    folder."""
    source = f"{table}/{column}"
    folder = Path(root) / table / column
    seeds = campaign.record_seeds(folder)
    twin = campaign.TABLES[table].same_as.get(column)
    if not seeds and twin is not None:
        source, folder = twin, Path(root) / twin
        seeds = campaign.record_seeds(folder)
    if not seeds:
        return None, source, []
    t, c = source.split("/")
    parts = [
        campaign.load_record(campaign.record_path(folder, s), {"table": t, "column": c})
        for s in seeds
    ]
    try:
        return Results.concat(parts), source, [p.meta for p in parts]
    except ValueError as e:
        raise ValueError(
            f"the records in {folder} do not join ({e}): every seed of a column must be run "
            "with the same settings; move the odd ones away"
        ) from None


def column_metrics(table: campaign.Table, res: Results) -> dict[str, dict]:
    """Each Table metric's `metrics.summarise` dict over a column's seeds."""
    if table.kind == "qlearning":
        from experiments import grid_qlearning

        return grid_qlearning.summarise_result(campaign.qlearning_result(res))
    entry = driver.summarise_config(res)
    out = dict(entry["metrics"])
    if table.name == "khepera":
        from experiments import khepera

        shares = khepera.switch_shares(entry["counters"])
        if "recomputed_share" in shares:
            out["recomputed_share"] = metrics.summarise(shares["recomputed_share"])
    return out


def paper_numbers(table: campaign.Table) -> dict[str, dict]:
    """metric -> {column: the paper's value, "p": its p-value} for a table (`plots.paper_numbers`;
    the Q-learner's mapped from grid steps onto its columns)."""
    steps = {c: {"step": step} for c, step in campaign.QLEARNING_STEPS.items()}
    return plots.paper_numbers(table.experiment, {"configs": steps})


def _values(m: dict | None) -> list[float]:
    return [] if m is None else [math.nan if v is None else v for v in m["values"]]


def build(root: str | Path) -> list[TableReport]:
    """Every table of `campaign.TABLES` from the records under `root`."""
    root = plots.resolve(root)
    if not root.is_dir():
        raise ValueError(f"results folder {root} does not exist (run experiments.campaign)")
    reports = []
    for name, table in campaign.TABLES.items():
        cols = {}
        for column in table.columns:
            res, source, metas = load_column(root, name, column)
            m = {} if res is None else column_metrics(table, res)
            here = campaign.setting(name, column)
            diff = [] if res is None else campaign.differences(res.meta, here)
            cols[column] = ColumnRecords(name, column, source, res, m, diff, metas)
        paper = paper_numbers(table)
        if table.kind == "qlearning":
            names = list(QLEARNING_ROWS)
        else:
            probes = campaign.setting(name, table.columns[0]).probes
            names = list(paper) + [c for c in driver.shown_columns(probes) if c not in paper]
            names = [n for n in names if n in paper or any(n in c.metrics for c in cols.values())]
        rows = []
        for metric in names:
            ours = {
                c: cols[c].metrics.get(metric) if cols[c].results is not None else None
                for c in table.columns
            }
            p_ours = None
            if table.compare is not None:
                a, b = (_values(ours[c]) for c in table.compare)
                with warnings.catch_warnings():  # equal seeds: scipy warns, p is NaN
                    warnings.simplefilter("ignore", RuntimeWarning)
                    p_ours = metrics.ttest(a, b)[1]
            ref = paper.get(metric, {})
            rows.append(
                Row(metric, ours, {c: ref.get(c) for c in table.columns}, p_ours, ref.get("p"))
            )
        reports.append(TableReport(table, cols, rows))
    return reports


# ------------------------------------------------------------------------------ text


def is_stability(metric: str) -> bool:
    return metric.startswith("stability")


def cell_text(m: dict | None, metric: str) -> str:
    """Ours in a table: mean ± sample std (the seeds behind it), or "not run"."""
    if m is None or m.get("n_seeds", 0) == 0:
        return "not run"
    n, total = m["n"], m["n_seeds"]
    if m["mean"] is None:
        return f"none of {total} stabilised" if is_stability(metric) else f"n/a ({total} seeds)"
    spread = f" ± {m['std']:.3g}" if m["std"] is not None else ""
    if is_stability(metric):
        count = f"{n}/{total} stabilised"
    else:
        count = f"n={n}" + (f" of {total}" if n < total else "")
    return f"{m['mean']:.4g}{spread} ({count})"


def _p_text(p) -> str:
    if p is None:
        return "—"
    if isinstance(p, str):
        return p
    return "n/a" if not math.isfinite(p) else f"{p:.3g}"


def _paper_text(v) -> str:
    return "—" if v is None else str(v)


def interval(m: dict, confidence: float = CONFIDENCE) -> tuple[float, float] | None:
    """The `confidence` t interval of our mean (None below 2 seeds)."""
    if m is None or m.get("std") is None or m["n"] < 2:
        return None
    half = stats.t.ppf(0.5 + confidence / 2, m["n"] - 1) * m["std"] / math.sqrt(m["n"])
    return m["mean"] - half, m["mean"] + half


def verdicts(rep: TableReport) -> list[str]:
    """One line per paper number of a column with records: reproduced (the paper's mean in the
    95% interval of ours) or not, plainly, with our value and its spread; and the t-tests whose
    verdict at 0.05 differs from the paper's."""
    lines = []
    for row in rep.rows:
        for col in rep.table.columns:
            ref, m = row.paper.get(col), row.ours.get(col)
            numeric = isinstance(ref, int | float) and not isinstance(ref, bool)
            if not numeric or m is None or m.get("n_seeds", 0) == 0:
                continue
            what = f"- {row.metric}, {col} (paper {ref:g}):"
            ours, total = cell_text(m, row.metric), m["n_seeds"]
            ci = interval(m)
            if m["mean"] is None and is_stability(row.metric):
                lines.append(f"{what} **not reproduced**: none of {total} seeds stabilised")
            elif ci is None:
                lines.append(f"{what} ours {ours}: too few seeds for an interval")
            elif ci[0] <= ref <= ci[1]:
                lines.append(f"{what} consistent: ours {ours}, 95% CI [{ci[0]:.4g}, {ci[1]:.4g}]")
            else:
                lines.append(
                    f"{what} **not reproduced**: ours {ours}, 95% CI [{ci[0]:.4g}, {ci[1]:.4g}]"
                )
            if is_stability(row.metric) and 0 < m["n"] < total:
                lines.append(
                    f"  ({total - m['n']} of {total} seeds never stabilised; the mean is over "
                    "the others)"
                )
        p_paper = row.p_paper
        if isinstance(p_paper, int | float) and row.p_ours is not None:
            if math.isfinite(row.p_ours) and (p_paper < 0.05) != (row.p_ours < 0.05):
                a, b = rep.table.compare
                lines.append(
                    f"- {row.metric}, {a} vs {b}: the paper's p = {p_paper:g} and ours "
                    f"p = {row.p_ours:.3g} fall on opposite sides of 0.05"
                )
    return lines


def _seed_list(seeds) -> str:
    seeds = sorted(int(s) for s in seeds)
    if seeds == list(range(seeds[0], seeds[-1] + 1)) and len(seeds) > 2:
        return f"{seeds[0]}-{seeds[-1]}"
    return ", ".join(map(str, seeds))


def _wall_time(metas: list[dict]) -> float:
    """Seconds of runs behind the records, each batch counted once."""
    batches = {}
    for meta in metas:
        key = tuple((meta.get("extra") or {}).get("batch") or [id(meta)])
        batches[key] = meta.get("wall_time") or 0.0
    return float(sum(batches.values()))


def provenance(c: ColumnRecords) -> str:
    """Where a column's numbers come from, in one line."""
    if c.results is None:
        return f"- {c.column}: not run (no records in `{c.table}/{c.column}/`)"
    metas = c.metas
    commits = sorted({str(m.get("commit")) for m in metas})
    machines = sorted(
        {str(((m.get("extra") or {}).get("machine") or {}).get("cpu")) for m in metas}
    )
    profiles = sorted({str((m.get("extra") or {}).get("profile")) for m in metas})
    line = (
        f"- {c.column}: {c.n_seeds} seeds ({_seed_list(c.results.seeds)}) in "
        f"`{c.source}/`, commit {', '.join(commits)}, "
        f"{reproduce.duration(_wall_time(metas))} of runs on {', '.join(machines)}"
        f" (profile {', '.join(profiles)})"
    )
    if c.source != f"{c.table}/{c.column}":
        line += f"; the records of {c.source}, run with the same settings"
    if c.differences:
        shown = "; ".join(c.differences[:6]) + ("; ..." if len(c.differences) > 6 else "")
        line += f". **Not the paper's settings** as the campaign runs them now: {shown}"
    return line


def markdown_table(rep: TableReport) -> plots.Table:
    cols = rep.table.columns
    header = ["metric"]
    for c in cols:
        header += [f"{c} (ours)", f"{c} (paper)"]
    compare = rep.table.compare
    if compare:
        header += [f"p {compare[0]} vs {compare[1]} (ours)", "p (paper)"]
    runs = _paper_text(rep.table.paper_runs)
    rows = [["seeds", *[x for c in cols for x in (str(rep.columns[c].n_seeds), runs)]]]
    if compare:
        rows[0] += ["", ""]
    for r in rep.rows:
        row = [r.metric]
        for c in cols:
            row += [cell_text(r.ours[c], r.metric), _paper_text(r.paper.get(c))]
        if compare:
            row += [_p_text(r.p_ours), _p_text(r.p_paper)]
        rows.append(row)
    return plots.Table(header, rows)


def _optimum(table: campaign.Table, column: str):
    exp = {e.name: e for e in reproduce.EXPERIMENTS}.get(table.experiment)
    opt = None if exp is None else exp.optimum
    return opt.get(column) if isinstance(opt, dict) else opt


def figures(rep: TableReport, out: Path) -> list[str]:
    """The figure of each column with records, saved under out/figures; markdown lines."""
    lines = []
    for c in rep.columns.values():
        if c.results is None:
            continue
        title = f"{rep.table.name}/{c.column} ({c.n_seeds} seeds)"
        curves = c.results.curves
        if rep.table.kind == "qlearning":
            fig = plots.steps_figure(curves, title)
        else:
            fig = plots.plot_panels(curves, title, _optimum(rep.table, c.column))
        path = plots.save(fig, out / "figures" / f"{rep.table.name}-{c.column}.png")
        lines += [f"![{rep.table.name} {c.column}]({path.relative_to(out).as_posix()})", ""]
    return lines


def report_text(reports: list[TableReport], root: Path, out: Path, command: str) -> str:
    when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    total = sum(r.n_records for r in reports)
    lines = [
        "# The paper's tables from the seed records",
        "",
        f"Written {when} by `{command}` from {total} seed records under `{root}` "
        "(`python -m experiments.campaign` writes them; docs/results.md describes them).",
        "",
        "Ours: mean ± sample std over the seeds, with the seeds behind each number (n; for a "
        "time to stability, the seeds that stabilised of those run, the others dropped). The "
        "paper's numbers are the means of its runs (ten for Tables 1-3). p: Student's "
        "two-sample t-test between the table's two columns over the seeds, as the paper's "
        "tables report it. A paper number "
        "counts as reproduced when it lies inside the 95% t interval of our mean; a column no "
        'record covers says "not run".',
        "",
    ]
    for rep in reports:
        lines += [f"## {rep.table.title}", ""]
        lines += [provenance(c) for c in rep.columns.values()]
        lines += ["", markdown_table(rep).markdown(), ""]
        v = verdicts(rep)
        if v:
            lines += ["Against the paper:", "", *v, ""]
        lines += figures(rep, out)
    return "\n".join(lines) + "\n"


def _short(m: dict | None, metric: str) -> str:
    if m is None or m.get("n_seeds", 0) == 0:
        return "not run"
    if m["mean"] is None:
        return "none stable" if is_stability(metric) else "n/a"
    text = f"{m['mean']:.4g}"
    if is_stability(metric) and m["n"] < m["n_seeds"]:
        text += f" ({m['n']} stable)"
    return text


def short_title(table: campaign.Table) -> str:
    """ "Table 1", "Mountain car", ...: a table's title up to its colon, comma or bracket."""
    return table.title.split(":")[0].split(",")[0].split(" (")[0]


def readme_block(reports: list[TableReport], root: Path, command: str) -> str:
    """The README's compact table: per column, ours / the paper's for the Table metrics."""
    header = ["table", "column", "seeds", *README_METRICS, "other"]
    rows = []
    for rep in reports:
        by_metric = {r.metric: r for r in rep.rows}
        label = short_title(rep.table)
        for col in rep.table.columns:
            c = rep.columns[col]
            cells = []
            for metric in README_METRICS:
                r = by_metric.get(metric)
                if r is None or (r.paper.get(col) is None and c.results is None):
                    cells.append("")
                    continue
                cells.append(f"{_short(r.ours[col], metric)} / {_paper_text(r.paper.get(col))}")
            other = [
                f"{r.metric} {_short(r.ours[col], r.metric)} / {_paper_text(r.paper.get(col))}"
                for r in rep.rows
                if r.metric not in README_METRICS and r.paper.get(col) is not None
            ]
            rows.append([label, col, str(c.n_seeds), *cells, "; ".join(other)])
    total = sum(r.n_records for r in reports)
    return "\n".join(
        [
            f"Ours / the paper's, generated by `{command}` from the {total} seed records under "
            f"`{root}` (ours: the mean over the seeds, stability over those that stabilised; the "
            f"paper's: the mean of its runs). `{root}/REPORT.md` has the spreads, t-tests, "
            "verdicts and figures.",
            "",
            plots.Table(header, rows).markdown(),
        ]
    )


def _block_bounds(path: Path) -> tuple[str, int, int]:
    text = Path(path).read_text()
    b, e = text.find(BEGIN), text.find(END)
    if b < 0 or e < b:
        raise ValueError(
            f"{path} has no {BEGIN} ... {END} block (begin before end): add those two lines "
            "where the results table goes"
        )
    return text, b, e


def replace_block(path: Path, block: str) -> None:
    """Put `block` between the README's results markers (the rest of the file unchanged)."""
    text, b, e = _block_bounds(path)
    Path(path).write_text(text[: b + len(BEGIN)] + "\n" + block + "\n" + text[e:])


def write(
    root: str | Path,
    out: str | Path | None = None,
    readme: str | Path | None = None,
    command: str | None = None,
) -> Path:
    """REPORT.md (and figures) from the records under `root`; with `readme`, its block."""
    root = plots.resolve(root)
    command = command or f"python -m experiments.reproduce --from-results {root}"
    if readme is not None:
        _block_bounds(readme)  # a README without the block fails before any work
    reports = build(root)
    out = Path(out) if out is not None else root
    out.mkdir(parents=True, exist_ok=True)
    path = out / "REPORT.md"
    path.write_text(report_text(reports, root, out, command))
    if readme is not None:
        replace_block(Path(readme), readme_block(reports, root, command))
    return path
