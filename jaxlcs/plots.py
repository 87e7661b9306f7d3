"""Host side: the paper's figures and tables from saved results, and pictures of a learned
population. The notebooks and `experiments/reproduce.py` draw through this module only, so both
show the same figures.

Results follow the layout every experiment script writes (`experiments/grid_nxcsf.py`):
`<folder>/summary.json` with one entry per configuration under "configs" (each with "metrics",
every metric a `jaxlcs.metrics.summarise` dict) and `<folder>/<name>_curves.npz` of [S, T] arrays.
Exploit trial k is explore + exploit trial 2k + 1 (`metrics.probe_trial_index`); population
statistics are taken every `record_every` trials, at the trials in "stats_trial". Under TCS the
curves also hold "exploit_formations" ([M] formations per exploit trial, SPEC 4.10).

Every figure is a bare `matplotlib.figure.Figure` (no pyplot state, any backend, Agg included).
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import warnings
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from matplotlib.colors import ListedColormap
from matplotlib.figure import Figure
from matplotlib.patches import Circle, FancyArrowPatch, Patch

import envs
from jaxlcs import metrics, snn, tcs, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.paper import NUMBERS
from jaxlcs.population import DONT_MATCH, N_OUTPUTS, Population

REPO_ROOT = Path(__file__).resolve().parents[1]
RATE_LABELS = {"mu": "μ", "psi": "ψ", "omega": "ω", "tau": "τ"}
ACTION_NAMES = {
    "gridworld": ("N", "E", "S", "W"),
    "gridworld-small-step": ("N", "E", "S", "W"),
    "mountain-car": ("left", "none", "right"),
    "khepera": ("forward", "right", "left"),
}
ACTION_NAMES["khepera-bump-inputs"] = ACTION_NAMES["khepera-bump-tracked"] = ACTION_NAMES["khepera"]
TABLE_METRICS = (
    "stability",
    "mutation",
    "neurons",
    "connectivity",
    "macroclassifiers",
    "final_exploit_steps",
)


# --------------------------------------------------------------------------------------------
# Loading results


@dataclasses.dataclass
class Experiment:
    """One experiment's saved results: summary.json and each configuration's curves."""

    folder: Path
    summary: dict
    curves: dict[str, dict[str, np.ndarray]]

    @property
    def configs(self) -> list[str]:
        return list(self.summary.get("configs", {}))

    @property
    def name(self) -> str:
        return self.summary.get("experiment", self.folder.name)


def resolve(folder: str | Path) -> Path:
    """A results path as given, or else relative to the repository root (notebooks run in
    notebooks/, scripts at the root)."""
    folder = Path(folder)
    if folder.exists() or folder.is_absolute():
        return folder
    return REPO_ROOT / folder


def default_results(experiment: str) -> Path:
    """Where an experiment's quick results usually are: `reproduce --quick`'s folder, else the
    script's own `--quick` folder (the first that exists; the first if neither does)."""
    candidates = [Path("results/reproduce-quick") / experiment, Path(f"results/{experiment}-quick")]
    return next((c for c in candidates if resolve(c).exists()), candidates[0])


def load_experiment(folder: str | Path, hint: str | None = None) -> Experiment:
    """summary.json and every `<config>_curves.npz` of a results folder.

    Raises FileNotFoundError naming the folder (and `hint`, the command that makes it) when the
    folder or its summary is missing. A configuration without a curves file gets empty curves.
    """
    path = resolve(folder)
    summary_path = path / "summary.json"
    if not summary_path.exists():
        what = "does not exist" if not path.exists() else "holds no summary.json"
        make = f"; make it with `{hint}` or point RESULTS at another folder" if hint else ""
        raise FileNotFoundError(f"results folder {path} {what}{make}")
    summary = json.loads(summary_path.read_text())
    curves = {}
    for name in summary.get("configs", {}):
        file = path / f"{name}_curves.npz"
        if file.exists():
            with np.load(file) as z:
                curves[name] = {k: z[k] for k in z.files}
        else:
            curves[name] = {}
    return Experiment(path, summary, curves)


# --------------------------------------------------------------------------------------------
# Curves -> the paper's four panels


def block_mean(values: np.ndarray, window: int) -> np.ndarray:
    """Means of consecutive blocks of `window` along the last axis: [S, T] -> [S, ceil(T/window)]
    (the last block may be shorter; NaNs are ignored)."""
    values = np.asarray(values, float)
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    n = -(-values.shape[-1] // window)
    pad = n * window - values.shape[-1]
    padded = np.pad(values, [(0, 0)] * (values.ndim - 1) + [(0, pad)], constant_values=np.nan)
    blocks = padded.reshape(values.shape[:-1] + (n, window))
    with np.errstate(invalid="ignore"):
        return np.nanmean(blocks, axis=-1)


def exploit_trials(n_exploit: int, window: int) -> np.ndarray:
    """Trial (explore + exploit) at the centre of each block of `window` exploit trials."""
    trials = metrics.probe_trial_index(np.arange(n_exploit))  # exploit k is trial 2k + 1 too
    return block_mean(trials[None, :], window)[0]


def band(ax, x: np.ndarray, values: np.ndarray, label: str | None = None, **line) -> None:
    """Mean over seeds of values [S, T] as a line, with mean ± std (sample) as a band."""
    values = np.atleast_2d(np.asarray(values, float))
    with np.errstate(invalid="ignore"):
        mean = np.nanmean(values, axis=0)
    (drawn,) = ax.plot(x, mean, label=label, **line)
    if values.shape[0] > 1:
        std = np.nanstd(values, axis=0, ddof=1)
        ax.fill_between(x, mean - std, mean + std, color=drawn.get_color(), alpha=0.2, lw=0)


def _has(curves: dict, key: str) -> bool:
    return key in curves and np.asarray(curves[key]).size > 0


def _not_recorded(ax, what: str) -> None:
    ax.text(0.5, 0.5, f"{what}: not recorded", ha="center", va="center", transform=ax.transAxes)


def plot_steps(ax, curves: dict, optimum: float | None = None, window: int = 25) -> None:
    """Panel (a): steps to goal per exploit trial (block means of `window` trials).

    Under TCS ("exploit_formations" present) the [M] formations are the main series (SPEC 4.10)
    and the discrete steps go on a second axis. The optimum is a dashed line: the per-trial
    optimum when the curves hold it ("exploit_optimal_steps"), else the constant `optimum`.
    """
    tcs = _has(curves, "exploit_formations")
    main = "exploit_formations" if tcs else "exploit_steps"
    if not _has(curves, main):
        _not_recorded(ax, "steps to goal")
        return
    y = np.atleast_2d(curves[main])
    x = exploit_trials(y.shape[-1], window)
    band(ax, x, block_mean(y, window), label="[M] formations" if tcs else "steps", color="C0")
    if _has(curves, "exploit_optimal_steps") and not tcs:
        opt = block_mean(np.atleast_2d(curves["exploit_optimal_steps"]), window)
        ax.plot(x, np.nanmean(opt, axis=0), "k--", lw=1, label="optimum")
    elif optimum is not None:
        ax.axhline(optimum, color="k", ls="--", lw=1, label=f"optimum {optimum:g}")
    ax.set_ylabel("[M] formations to goal" if tcs else "steps to goal")
    ax.set_xlabel("trials")
    if tcs and _has(curves, "exploit_steps"):
        twin = ax.twinx()
        band(twin, x, block_mean(np.atleast_2d(curves["exploit_steps"]), window), color="C1")
        twin.set_ylabel("discrete steps", color="C1")
        ax.plot([], [], color="C1", label="discrete steps (right)")
    ax.legend(fontsize="small")


DROP_LABELS = {
    "drop_forced": "forced (a bump)",
    "drop_timeout": "timeout",
    "drop_none_match": "no member matches",
    "drop_roulette": "roulette picked [D]",
}


def plot_drops(curves: dict, window: int = 25, title: str | None = None) -> Figure:
    """Where a TCS run's exploit [M] formations come from (SPEC 4.5-4.7): per block of `window`
    exploit trials, (left) the formations per trial stacked as the start's [M] plus the drops of
    each reason (`exploit_drop_*` curves; forced is a Khepera bump, SPEC 5.5), with the recorded
    formations as a black line over them, and (right) each reason's drops per 1000 discrete
    steps (control periods on Khepera), which tells longer trials from more frequent drops.
    Means over seeds. Raises ValueError naming what is missing when the curves have no
    formations or no per-trial drops (runs from before the drops were recorded)."""
    names = [f"exploit_{r}" for r in tcs.DROPS]
    missing = [k for k in ["exploit_formations", "exploit_steps", *names] if not _has(curves, k)]
    if missing:
        raise ValueError(
            f"plot_drops needs the TCS curves {missing} (runs since the per-trial drops were "
            "recorded; `experiments.analysis.snapshots` splits older runs that kept snapshots)"
        )

    def means(key: str) -> np.ndarray:  # [blocks]: a curve's block means, averaged over seeds
        y = np.atleast_2d(np.asarray(curves[key], float))
        return np.nanmean(block_mean(y, window), axis=0)  # block_mean refuses a window < 1

    forms = np.atleast_2d(curves["exploit_formations"])
    x = exploit_trials(forms.shape[-1], window)
    drops = [means(k) for k in names]
    labels = [DROP_LABELS.get(r, r) for r in tcs.DROPS]
    fig = Figure(figsize=(11, 4), layout="constrained")
    left, right = fig.subplots(1, 2)
    colors = [f"C{i}" for i in range(len(drops) + 1)]  # the same reason, the same colour
    left.stackplot(
        x, np.ones_like(x), *drops, labels=["the start's [M]", *labels], colors=colors, alpha=0.8
    )
    left.plot(x, means("exploit_formations"), "k-", lw=1.5, label="[M] formations (recorded)")
    left.set_xlabel("trials")
    left.set_ylabel("per exploit trial")
    left.legend(fontsize="small")
    steps = means("exploit_steps")
    with np.errstate(invalid="ignore", divide="ignore"):
        for d, label, color in zip(drops, labels, colors[1:], strict=True):
            right.plot(x, 1000 * d / steps, label=label, color=color)
    right.set_xlabel("trials")
    right.set_ylabel("drops per 1000 steps")
    right.legend(fontsize="small")
    if title:
        fig.suptitle(title)
    return fig


def _stat_x(curves: dict) -> np.ndarray:
    return np.atleast_2d(curves["stats_trial"])[0]


def steps_figure(
    curves: dict, title: str | None = None, optimum: float | None = None, window: int = 25
) -> Figure:
    """Panel (a) alone, for runs that record no population (the Q-learning baseline)."""
    fig = Figure(figsize=(7, 4), layout="constrained")
    plot_steps(fig.subplots(), curves, optimum, window)
    if title:
        fig.suptitle(title)
    return fig


def plot_stats(ax, curves: dict, keys: Sequence[str], ylabel: str, labels=None) -> None:
    """A population statistic (or several) recorded every `record_every` trials."""
    if not _has(curves, "stats_trial") or not all(_has(curves, k) for k in keys):
        _not_recorded(ax, ylabel)
        return
    x = _stat_x(curves)
    for i, k in enumerate(keys):
        band(ax, x, np.atleast_2d(curves[k]), label=None if labels is None else labels[i])
    ax.set_xlabel("trials")
    ax.set_ylabel(ylabel)
    if labels is not None:
        ax.legend(fontsize="small", ncol=len(keys))


def plot_panels(
    curves: dict,
    title: str | None = None,
    optimum: float | None = None,
    window: int = 25,
    fig: Figure | None = None,
) -> Figure:
    """The paper's four panels of one configuration: (a) steps to goal, (b) connected hidden
    neurons, (c) mean μ ψ ω τ, (d) enabled connections %. Means over seeds, bands ± std."""
    fig = Figure(figsize=(11, 6.5), layout="constrained") if fig is None else fig
    ax = fig.subplots(2, 2).ravel()
    plot_steps(ax[0], curves, optimum, window)
    plot_stats(ax[1], curves, ["connected"], "connected hidden neurons")
    rates = list(RATE_LABELS)
    plot_stats(ax[2], curves, rates, "self-adaptive rate", [RATE_LABELS[r] for r in rates])
    plot_stats(ax[3], curves, ["connectivity"], "enabled connections (%)")
    for a, letter in zip(ax, "abcd", strict=True):
        a.set_title(f"({letter})", loc="left")
    if title:
        fig.suptitle(title)
    return fig


def plot_steps_compared(
    exp: Experiment,
    configs: Sequence[str] | None = None,
    optimum: float | None = None,
    window: int = 25,
    key: str = "exploit_steps",
) -> Figure:
    """Steps to goal (curve `key`) of several configurations on one axes."""
    fig = Figure(figsize=(7, 4), layout="constrained")
    ax = fig.subplots()
    for name in configs or exp.configs:
        c = exp.curves.get(name, {})
        if _has(c, key):
            y = np.atleast_2d(c[key])
            band(ax, exploit_trials(y.shape[-1], window), block_mean(y, window), label=name)
    if optimum is not None:
        ax.axhline(optimum, color="k", ls="--", lw=1, label=f"optimum {optimum:g}")
    ax.set_xlabel("trials")
    ax.set_ylabel(key.replace("_", " "))
    ax.legend(fontsize="small")
    return fig


def panel_figures(
    exp: Experiment, optimum: float | dict | None = None, window: int = 25
) -> dict[str, Figure]:
    """`plot_panels` of every configuration; `optimum` is one number or one per configuration."""
    figs = {}
    for name in exp.configs:
        opt = optimum.get(name) if isinstance(optimum, dict) else optimum
        figs[name] = plot_panels(exp.curves[name], f"{exp.name}: {name}", opt, window)
    return figs


def save(fig: Figure, path: str | Path) -> Path:
    """Write a figure as PNG (dpi 110); returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    return path


# --------------------------------------------------------------------------------------------
# Tables: ours beside the paper's


@dataclasses.dataclass
class Table:
    """A table as header + rows of strings; shows as markdown in a notebook, text when printed."""

    header: list[str]
    rows: list[list[str]]

    def markdown(self) -> str:
        lines = ["| " + " | ".join(self.header) + " |", "|" + "---|" * len(self.header)]
        lines += ["| " + " | ".join(r) + " |" for r in self.rows]
        return "\n".join(lines)

    def _repr_markdown_(self) -> str:
        return self.markdown()

    def __str__(self) -> str:
        widths = [
            max(len(r[i]) for r in [self.header, *self.rows]) for i in range(len(self.header))
        ]
        lines = [
            [c.ljust(w) for c, w in zip(r, widths, strict=True)] for r in [self.header, *self.rows]
        ]
        return "\n".join("  ".join(r).rstrip() for r in lines)


def overview(exp: Experiment) -> Table:
    """One row per configuration: trials, seeds, seeds stabilised, wall time and env steps."""
    rows = []
    for name, e in exp.summary.get("configs", {}).items():
        stab = e.get("stabilised") or []
        wall = e.get("wall_time_s")
        rows.append(
            [
                name,
                str(e.get("n_trials", "")),
                str(len(e.get("seeds", stab))),
                f"{sum(map(bool, stab))}/{len(stab)}" if stab else "",
                "" if wall is None else f"{wall:.0f} s",
                str(e.get("env_steps", "")),
            ]
        )
    return Table(["configuration", "trials", "seeds", "stabilised", "wall time", "env steps"], rows)


def paper_numbers(experiment: str, summary: dict | None = None) -> dict:
    """The paper's numbers for an experiment as metric -> {config: value, "p": p}.

    From `jaxlcs.paper.NUMBERS`. Numbers keyed by grid step (grid_qlearning's) are mapped onto
    the configurations of `summary` whose "step" matches.
    """
    paper = NUMBERS.get(experiment)
    if paper is None:
        return {}
    if all(isinstance(k, str) for k in paper):
        return paper
    out: dict[str, dict] = {"stability": {}, "final_exploit_steps": {}}
    for name, entry in (summary or {}).get("configs", {}).items():
        ref = paper.get(entry.get("step"))
        if ref is None:
            continue
        if ref.get("stability") is not None:
            out["stability"][name] = ref["stability"]
        out["final_exploit_steps"][name] = f"{ref['steps']} (opt {ref['optimum']})"
    return out


def _float(v) -> float:
    return math.nan if v is None else float(v)


def _ours_text(m: dict, col: str) -> str:
    if m.get("mean") is None:
        text = "n/a"
    else:
        std = m.get("std")
        text = f"{m['mean']:.4g} ± {0.0 if std is None else std:.3g}"
    if col == "stability" or m.get("n", 0) < m.get("n_seeds", 0):
        text += f" ({m.get('n', 0)}/{m.get('n_seeds', 0)}{' stable' if col == 'stability' else ''})"
    return text


def _p_text(p) -> str:
    if isinstance(p, str):
        return p
    return "" if p is None else ("n/a" if not math.isfinite(p) else f"{p:.3g}")


def comparison_table(
    summary: dict,
    paper: dict | None = None,
    configs: Sequence[str] | None = None,
    columns: Sequence[str] | None = None,
    pvalues: bool = True,
) -> Table:
    """Each metric's mean ± std per configuration beside the paper's, with the t-test p-value
    between the two configurations when there are exactly two (Student's, as in the paper).

    columns: metrics to show; default the paper's table columns (`TABLE_METRICS`) the summary has.
    pvalues: False drops our p column (configurations that are not a comparison, e.g. two grids).
    """
    paper = paper or {}
    configs = list(configs or summary.get("configs", {}))
    entries = [summary["configs"][c]["metrics"] for c in configs]
    if columns is None:
        have = set().union(*(e.keys() for e in entries)) if entries else set()
        columns = [c for c in TABLE_METRICS if c in have] + sorted(have - set(TABLE_METRICS))
    header = ["metric", *[f"{c} (ours)" for c in configs]]
    if paper:
        header += [f"{c} (paper)" for c in configs]
    pvalues = pvalues and len(configs) == 2
    paper_p = any("p" in ref for ref in paper.values())
    header += (["p (ours)"] if pvalues else []) + (["p (paper)"] if paper_p else [])
    rows = []
    for col in columns:
        ms = [e.get(col, {}) for e in entries]
        row = [col, *[_ours_text(m, col) for m in ms]]
        ref = paper.get(col, {})
        if paper:
            row += [str(ref.get(c, "")) for c in configs]
        if pvalues:
            a, b = ([_float(v) for v in m.get("values", [])] for m in ms)
            with warnings.catch_warnings():  # identical seeds: scipy warns, p is NaN or 1
                warnings.simplefilter("ignore", RuntimeWarning)
                row.append(_p_text(metrics.ttest(a, b)[1]))
        if paper_p:
            row.append(_p_text(ref.get("p")))
        rows.append(row)
    return Table(header, rows)


# --------------------------------------------------------------------------------------------
# Inside a learned population


@dataclasses.dataclass
class Inspect:
    """One seed's population with what it takes to evaluate it (host copies as numpy arrays)."""

    pop: Population
    config: XCSFConfig
    env_name: str
    env_params: object = None
    source: str = ""

    @property
    def n_inputs(self) -> int:
        return self.pop.pred_w.shape[-1] - 1


def seed_population(pop: Population, seed_index: int = 0) -> Population:
    """The population of one seed out of a seed-batched one (as in `Run.state.pop`)."""
    return jax.tree.map(lambda a: np.asarray(a[seed_index]), pop)


def load_population(path: str | Path, seed_index: int = 0) -> Inspect:
    """One seed's population from a `Run` checkpoint (`Run.save`)."""
    from jaxlcs.runner import Run

    run = Run.load(resolve(path))
    return Inspect(
        seed_population(run.state.pop, seed_index),
        run.config,
        run.env_name,
        run.env_params,
        f"{path} (seed {run.seeds[seed_index]})",
    )


def population_path(exp: Experiment, config: str, checkpoint=None) -> Path | None:
    """The checkpoint to look inside: `checkpoint` if given, else `<folder>/<config>.final.ckpt`,
    `<folder>/<config>.ckpt` (a run still going or interrupted), else (a folder
    `experiments.merge` wrote) the final checkpoint of the first of its parts that has one.
    Returns None, saying why, if none exists."""
    if checkpoint:
        candidates = [checkpoint]
    else:
        parts = exp.summary.get("configs", {}).get(config, {}).get("parts", [])
        candidates = [
            exp.folder / f"{config}.final.ckpt",
            exp.folder / f"{config}.ckpt",
            *(Path(p["folder"]) / f"{config}.final.ckpt" for p in parts),
        ]
    for c in candidates:
        if resolve(c).exists():
            return resolve(c)
    print(
        f"No population checkpoint for {config!r} in {exp.folder} (tried "
        f"{', '.join(str(c) for c in candidates)}). Finished runs keep only summaries and curves; "
        "set CHECKPOINT to a Run checkpoint to look inside a population."
    )
    return None


def find_population(exp: Experiment, config: str, checkpoint=None, seed_index: int = 0):
    """The population of `population_path`'s checkpoint (`load_population`); `seed_index` counts
    within that checkpoint's seeds. None, saying why, if there is no checkpoint."""
    path = population_path(exp, config, checkpoint)
    return None if path is None else load_population(path, seed_index)


def _n_actions(env_name: str) -> int:
    return len(ACTION_NAMES.get(env_name, ())) or int(envs.shared(env_name).num_actions)


@functools.partial(jax.jit, static_argnums=(1, 2))
def _decide(pop: Population, config: XCSFConfig, env_name: str, x: jax.Array):
    """Exploit decision at input x [I] with fresh membranes (device side): match [C],
    advocated action [C], PA [A], which actions have advocates [A], the greedy action."""
    table = xcsf.decode_table(env_name)
    match, act = xcsf.match_and_act(pop.net, pop.alive, x, table, config)
    p = xcsf.predict(pop.pred_w, x, config.x0)
    pa, present = xcsf.prediction_array(p, pop.fitness, match, act, _n_actions(env_name))
    best = jnp.argmax(jnp.where(present, pa, -jnp.inf))  # ties go to the lowest action
    return match, act, pa, present, best


@functools.partial(jax.jit, static_argnums=(2, 3, 4))
def _exploit_batch(pop: Population, xs: jax.Array, config: XCSFConfig, env_name: str, batch: int):
    def one(x):
        _, _, pa, present, best = _decide(pop, config, env_name, x)
        any_ = jnp.any(present)
        return jnp.where(any_, best, -1), jnp.where(any_, pa[best], jnp.nan)

    return jax.lax.map(one, xs, batch_size=batch)


def exploit_actions(
    insp: Inspect, xs: np.ndarray, batch: int = 64
) -> tuple[np.ndarray, np.ndarray]:
    """Greedy action [P] (-1 where nothing matches) and its PA value [P] at inputs xs [P, I].

    Each input is met with fresh membranes, as at a trial's first [M] (SPEC 2.7); ties go to the
    lowest action (the exploit policy breaks them at random)."""
    pop = jax.tree.map(jnp.asarray, insp.pop)
    xs = jnp.asarray(xs, jnp.float32)
    act, value = jax.device_get(_exploit_batch(pop, xs, insp.config, insp.env_name, batch))
    return np.asarray(act), np.asarray(value)


def _state_axes(
    env_name: str, env_params
) -> tuple[tuple[str, str], tuple[float, float, float, float]]:
    """Axis names and extent (x0, x1, y0, y1) of the physical state behind inputs in [0, 1]^2."""
    if env_name == "mountain-car":
        p = env_params
        lo, hi, v = (
            (-1.2, 0.6, 0.07) if p is None else (p.min_position, p.max_position, p.max_speed)
        )
        return ("position", "velocity"), (lo, hi, -v, v)
    return ("x", "y"), (0.0, 1.0, 0.0, 1.0)


def policy_map(insp: Inspect, resolution: int = 50) -> dict:
    """The exploit action over a resolution x resolution grid of inputs in [0, 1]^2 (grid world:
    the position; mountain car: the scaled (position, velocity)). Returns actions and values
    [res, res] (row = second input), the axis names and the physical extent."""
    if insp.n_inputs != 2:
        raise ValueError(
            f"a policy map needs a 2-input environment, {insp.env_name} has {insp.n_inputs}"
        )
    u = (np.arange(resolution) + 0.5) / resolution
    gx, gy = np.meshgrid(u, u)
    act, value = exploit_actions(insp, np.stack([gx.ravel(), gy.ravel()], axis=-1))
    names, extent = _state_axes(insp.env_name, insp.env_params)
    shape = (resolution, resolution)
    return {
        "actions": act.reshape(shape),
        "value": value.reshape(shape),
        "axes": names,
        "extent": extent,
    }


def plot_policy_map(insp: Inspect, resolution: int = 50, title: str | None = None) -> Figure:
    """Policy map (the exploit action at each state; grey: nothing matches) beside max PA."""
    pm = policy_map(insp, resolution)
    names = ACTION_NAMES.get(insp.env_name, tuple(str(a) for a in range(_n_actions(insp.env_name))))
    fig = Figure(figsize=(10, 4.2), layout="constrained")
    ax, ax_v = fig.subplots(1, 2)
    cmap = ListedColormap(["0.85", *[f"C{i}" for i in range(len(names))]])
    ax.imshow(
        pm["actions"] + 1,
        origin="lower",
        extent=pm["extent"],
        aspect="auto",
        cmap=cmap,
        vmin=0,
        vmax=len(names),
        interpolation="nearest",
    )
    handles = [Patch(color="0.85", label="no match")]
    handles += [Patch(color=f"C{i}", label=n) for i, n in enumerate(names)]
    ax.legend(handles=handles, fontsize="small", loc="upper left", bbox_to_anchor=(1.01, 1))
    ax.set_title("exploit action")
    im = ax_v.imshow(pm["value"], origin="lower", extent=pm["extent"], aspect="auto")
    fig.colorbar(im, ax=ax_v, label="max PA")
    ax_v.set_title("predicted payoff of that action")
    for a in (ax, ax_v):
        a.set_xlabel(pm["axes"][0])
        a.set_ylabel(pm["axes"][1])
    fig.suptitle(title or f"{insp.config.net} on {insp.env_name}: {insp.source}")
    return fig


def _input(insp: Inspect, x: Sequence[float]) -> np.ndarray:
    """x as one float32 input of the population's length, or a ValueError naming both."""
    x = np.asarray(x, np.float32)
    if x.shape != (insp.n_inputs,):
        raise ValueError(
            f"state must be {insp.n_inputs} inputs for this {insp.env_name} population, "
            f"got shape {x.shape}"
        )
    return x


def action_set(insp: Inspect, x: Sequence[float]) -> dict:
    """The exploit [A] at input x: its members' indices (most numerous first), the action, and
    the match-set size."""
    pop = jax.tree.map(jnp.asarray, insp.pop)
    match, act, _, present, best = jax.device_get(
        _decide(pop, insp.config, insp.env_name, jnp.asarray(_input(insp, x)))
    )
    if not present.any():
        return {"indices": np.zeros(0, int), "action": -1, "match_size": 0}
    members = np.flatnonzero(match & (act == best))
    order = np.argsort(-np.asarray(insp.pop.num)[members], kind="stable")
    return {"indices": members[order], "action": int(best), "match_size": int(match.sum())}


def _row(insp: Inspect, i: int):
    return jax.tree.map(lambda a: np.asarray(a[i]), insp.pop.net)


def draw_network(
    ax, net, n_inputs: int, kind: str, input_names: Sequence[str] | None = None
) -> None:
    """One classifier's network: inputs, alive hidden neurons and the three outputs as nodes,
    enabled links as arrows (red excitatory, blue inhibitory; width ~ |weight|), inhibitory
    hidden neurons filled blue. A hidden neuron's self-loop is a ring around it. `net` is one
    row of `Networks` (numpy)."""
    h = net.node_alive.shape[-1]
    alive = np.flatnonzero(net.node_alive)
    w = (
        np.asarray(snn.effective_weights(net))
        if kind == "snn"
        else np.where(net.enabled, net.weights, 0.0)
    )

    def column(n):
        return np.linspace(0.9, 0.1, n) if n > 1 else np.array([0.5])

    pos = {("in", i): (0.0, y) for i, y in zip(range(n_inputs), column(n_inputs), strict=True)}
    pos |= {("hid", j): (0.5, y) for j, y in zip(alive, column(len(alive)), strict=True)}
    pos |= {("out", k): (1.0, y) for k, y in zip(range(N_OUTPUTS), column(N_OUTPUTS), strict=True)}
    scale = max(np.abs(w).max(), 1e-9)
    for t, s in zip(*np.nonzero(net.enabled), strict=True):
        src = ("in", s) if s < n_inputs else ("hid", s - n_inputs)
        dst = ("hid", t) if t < h else ("out", t - h)
        if src not in pos or dst not in pos:
            continue
        color = "tab:red" if w[t, s] >= 0 else "tab:blue"
        width = 0.5 + 2.5 * abs(w[t, s]) / scale
        if src == dst:
            ax.add_patch(Circle(pos[src], 0.06, fill=False, ec=color, lw=width, zorder=2))
            continue
        rad = 0.35 if src[0] == dst[0] == "hid" else 0.0
        ax.add_patch(
            FancyArrowPatch(
                pos[src],
                pos[dst],
                arrowstyle="-|>",
                mutation_scale=8,
                color=color,
                lw=width,
                alpha=0.7,
                connectionstyle=f"arc3,rad={rad}",
                shrinkA=7,
                shrinkB=7,
            )
        )
    names = {
        "in": list(input_names or [f"x{i}" for i in range(n_inputs)]),
        "out": ["o1", "o2", "dm"],
    }
    for (layer, i), (px, py) in pos.items():
        if layer == "hid":
            text, face = f"h{i}", "lightsteelblue" if net.node_sign[i] < 0 else "mistyrose"
        else:
            text, face = names[layer][i], "0.9" if layer == "in" else "0.75"
        ax.scatter([px], [py], s=260, c=face, edgecolors="k", zorder=3)
        ax.text(px, py, text, ha="center", va="center", fontsize=7, zorder=4)
    ax.set_xlim(-0.15, 1.15)
    ax.set_ylim(0.0, 1.0)
    ax.set_axis_off()


def plot_action_set(insp: Inspect, x: Sequence[float], max_shown: int = 6) -> Figure:
    """The macroclassifiers of the exploit [A] at input x, each with its network drawn."""
    aset = action_set(insp, x)
    shown = aset["indices"][:max_shown]
    cols = max(1, min(3, len(shown)))
    rows = max(1, -(-len(shown) // cols))
    fig = Figure(figsize=(3.6 * cols, 3.2 * rows), layout="constrained")
    axes = np.atleast_1d(fig.subplots(rows, cols)).ravel()
    names = ACTION_NAMES.get(insp.env_name, ())
    action = names[aset["action"]] if 0 <= aset["action"] < len(names) else str(aset["action"])
    xs = ", ".join(f"{v:.3g}" for v in x)
    fig.suptitle(
        f"[A] at ({xs}): action {action}, {len(aset['indices'])} of "
        f"{aset['match_size']} matching macroclassifiers (most numerous shown)"
    )
    pop = insp.pop
    xt = np.concatenate([[insp.config.x0], np.asarray(x, float)])
    for ax, i in zip(axes, shown, strict=False):
        draw_network(ax, _row(insp, i), insp.n_inputs, insp.config.net)
        ax.set_title(
            f"#{i}: num {int(pop.num[i])}, F {float(pop.fitness[i]):.2g}, "
            f"p {float(np.asarray(pop.pred_w[i]) @ xt):.4g}",
            fontsize="small",
        )
    for ax in axes[len(shown) :]:
        ax.set_axis_off()
    if not len(shown):
        axes[0].text(0.5, 0.5, "no classifier matches this input", ha="center", va="center")
    return fig


@functools.partial(jax.jit, static_argnums=2)
def _trace(net, x: jax.Array, config: XCSFConfig) -> tuple[jax.Array, jax.Array]:
    """Spikes and membranes [window, I+H+O] of one classifier, fresh membranes (device side)."""
    params = snn.SNNParams.from_config(config)
    n_in, h = x.shape[0], net.node_alive.shape[-1]
    state = jax.tree.map(lambda a: a[0], snn.initial_state(1, n_in, h, params.c_ini))
    w_eff = snn.effective_weights(net)

    def body(state, _):
        s_in, _ = snn.lif(state.membrane[:n_in], x, params)  # what `step` computes first
        s_out, state = snn.step(w_eff, net.node_alive, x, state, params)
        return state, (jnp.concatenate([s_in, state.hidden_spikes, s_out]), state.membrane)

    _, out = jax.lax.scan(body, state, None, length=params.window)
    return out


def spike_trace(net, x: Sequence[float], config: XCSFConfig) -> dict:
    """The spikes and membranes of one spiking classifier over one evaluation (`window`
    sub-steps of `snn.step` on input x, fresh membranes). Returns spikes and membrane
    [window, I+H+O] (inputs, hidden, outputs), the output spike counts [O] and high bits [O]."""
    net = jax.tree.map(jnp.asarray, net)
    spikes, membrane = jax.device_get(_trace(net, jnp.asarray(x, jnp.float32), config))
    n_in, h = len(x), net.node_alive.shape[-1]
    counts = spikes[:, n_in + h :].sum(axis=0)
    return {
        "spikes": spikes,
        "membrane": membrane,
        "counts": counts,
        "high": counts >= config.high_spikes,
        "n_inputs": n_in,
        "node_alive": np.asarray(net.node_alive),
        "mthresh": float(config.snn_mthresh),
    }


def plot_spike_raster(insp: Inspect, x: Sequence[float], index: int | None = None) -> Figure:
    """Spike raster of one spiking classifier over its `window` sub-steps on input x: rows are
    the inputs, alive hidden neurons and outputs, shading the membrane after each sub-step, dots
    the spikes. Default classifier: the most numerous of the exploit [A] at x (else of all)."""
    if insp.config.net != "snn":
        raise ValueError(
            f"a spike raster needs a spiking population, this one is {insp.config.net!r}"
        )
    if index is None:
        members = action_set(insp, x)["indices"]
        alive = np.flatnonzero(insp.pop.alive)
        pool = members if len(members) else alive[np.argsort(-np.asarray(insp.pop.num)[alive])]
        index = int(pool[0])
    tr = spike_trace(_row(insp, index), _input(insp, x), insp.config)
    n_in, h = tr["n_inputs"], tr["node_alive"].shape[0]
    keep = [
        *range(n_in),
        *(n_in + np.flatnonzero(tr["node_alive"])),
        *range(n_in + h, n_in + h + N_OUTPUTS),
    ]
    labels = [f"x{i}" for i in range(n_in)] + [f"h{j}" for j in np.flatnonzero(tr["node_alive"])]
    labels += ["out1", "out2", "don't match"]
    fig = Figure(figsize=(6, 0.35 * len(keep) + 1.6), layout="constrained")
    ax = fig.subplots()
    steps = np.arange(1, tr["spikes"].shape[0] + 1)
    im = ax.imshow(
        tr["membrane"][:, keep].T,
        aspect="auto",
        cmap="Greys",
        vmin=0,
        vmax=tr["mthresh"],
        extent=(0.5, steps[-1] + 0.5, len(keep) - 0.5, -0.5),
    )
    fig.colorbar(im, ax=ax, label="membrane after sub-step")
    rows, cols = np.nonzero(tr["spikes"][:, keep].T)
    ax.scatter(steps[cols], rows, marker="o", s=60, c="tab:red", label="spike", zorder=3)
    ax.set_yticks(range(len(keep)), labels)
    ax.set_xticks(steps)
    ax.set_xlabel("sub-step")
    bits = ["high" if b else "low" for b in tr["high"]]
    ax.set_title(
        f"classifier #{index} on ({', '.join(f'{v:.3g}' for v in x)}): out1 {bits[0]}, "
        f"out2 {bits[1]}, don't-match {bits[DONT_MATCH]} (counts {tr['counts'].tolist()})",
        fontsize="small",
    )
    return fig
