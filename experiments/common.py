"""Helpers shared by the experiment scripts: machine description, result files, tables."""

from __future__ import annotations

import argparse
import dataclasses
import importlib.metadata
import json
import os
import platform
import sys
from collections.abc import Sequence
from pathlib import Path

import jax
import numpy as np

from jaxlcs.config import EXPLORE_SELECTIONS, XCSFConfig
from jaxlcs.runner import read_checkpoint  # noqa: F401 - re-exported for the scripts

VERSIONED = ("jaxlib", "numpy", "flax", "mujoco", "mujoco-mjx")


def _version(package: str) -> str | None:
    try:
        return importlib.metadata.version(package)
    except importlib.metadata.PackageNotFoundError:
        return None


def machine_info() -> dict:
    """CPU model, core count, platform and library versions, for every saved figure."""
    cpu = platform.processor() or ""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "jax_backend": jax.default_backend(),
        # The Khepera arena's contact dynamics amplify float differences, so its trials after the
        # first differ between MuJoCo builds: record the versions beside the figures.
        "versions": {name: _version(name) for name in VERSIONED},
        "command": " ".join(["python -m", _module_name()] + sys.argv[1:]),
    }


def _module_name() -> str:
    main = sys.modules.get("__main__")
    spec = getattr(main, "__spec__", None)
    return spec.name if spec is not None else (sys.argv[0] if sys.argv else "?")


def to_jsonable(obj):
    """numpy scalars and arrays to plain python, recursively; NaN stays NaN (json allows it)."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def checkpoint_name(path: str | os.PathLike) -> str:
    """The configuration a driver's checkpoint file names: `<name>.ckpt` (a running
    configuration) or `<name>.final.ckpt` (a finished one) -> `<name>`."""
    return Path(path).name.removesuffix(".ckpt").removesuffix(".final")


def write_json(path: str | os.PathLike, data) -> None:
    """Write JSON atomically (a killed run never leaves a half-written summary)."""
    path = Path(path)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(to_jsonable(data), indent=2, allow_nan=True))
    os.replace(tmp, path)


def write_npz(path: str | os.PathLike, arrays: dict) -> None:
    """Write arrays to a compressed .npz atomically (a killed run never leaves half a file)."""
    path = Path(path)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, **arrays)
    os.replace(tmp, path)


def require_at_least(name: str, value: int, lo: int) -> None:
    """Raise ValueError naming `name` (a flag or argument) unless value >= lo."""
    if value < lo:
        raise ValueError(f"{name} must be >= {lo}, got {value}")


def read_json(path: str | os.PathLike) -> dict:
    path = Path(path)
    return json.loads(path.read_text()) if path.exists() else {}


def config_name(folder: Path, name: str, names: Sequence[str]) -> str:
    """The configuration a `FOLDER[:NAME]` argument names among the folder's `names`: `name`, or
    the only one when `name` is empty; a `ValueError` lists them otherwise."""
    names = sorted(names)
    if not name:
        if len(names) > 1:
            raise ValueError(
                f"{folder} holds {len(names)} configurations; name one as {folder}:NAME, "
                f"NAME one of {names}"
            )
        (name,) = names
    if name not in names:
        raise ValueError(f"{folder} has no configuration {name!r}; it has {names}")
    return name


def format_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A plain-text table with aligned columns."""
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda r: "  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True))  # noqa: E731
    sep = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), sep, *(line(r) for r in rows)])


def mean_std_text(values: Sequence[float]) -> str:
    v = np.asarray([x for x in values if np.isfinite(x)], float)
    if v.size == 0:
        return "n/a"
    return f"{v.mean():.4g} ± {v.std(ddof=1) if v.size > 1 else 0.0:.3g}"


@dataclasses.dataclass(frozen=True)
class Reading:
    """An [A] choice of SPEC that an experiment can run side by side: each option maps to the
    suffix its configurations' names get ("" for the default) and the XCSFConfig overrides.
    `tcs_only`: offered by the TCS scripts only (it changes nothing without TCS); `xcs_only`:
    offered by the scripts without TCS only (TCS does not use it); `snn_only`: applied to
    spiking configurations only (it changes nothing in an MLP)."""

    flag: str
    default: str
    options: dict
    help: str
    tcs_only: bool = False
    snn_only: bool = False
    xcs_only: bool = False


def _explore_reading() -> Reading:
    """SPEC 1.6 [A]: the explore action of the multistep loop (`XCSFConfig.explore_selection`);
    the config's default gets the empty suffix."""
    default = XCSFConfig.explore_selection
    options = {
        o: ("", {}) if o == default else (f"-explore{o}", {"explore_selection": o})
        for o in EXPLORE_SELECTIONS
    }
    return Reading(
        "--explore",
        default,
        options,
        f"explore action (SPEC 1.6 [A]): {default} (default), "
        f"{', '.join(o for o in EXPLORE_SELECTIONS if o != default)}; TCS keeps its roulette",
        xcs_only=True,
    )


READINGS = {
    # SPEC 3.3 [A]: "fixed" is the default U(-0.1, 0.1) weight step; "mu" is N(0, mu), the step
    # scaled by the offspring's own mu as [XF] layer_mutate_weights does.
    "mutation_scale": Reading(
        "--mutation-scale",
        "fixed",
        {
            "fixed": ("", {}),
            "mu": ("-mu", {"mutation_scale": "mu", "mutation_distribution": "normal"}),
        },
        "weight-mutation step (SPEC 3.3 [A]): fixed U(-0.1, 0.1) (default), mu: N(0, mu)",
    ),
    # SPEC 8.1: eps0 = 0.005 relative to the reward range (eps0_abs = 5, the default) or literal.
    "eps0": Reading(
        "--eps0",
        "relative",
        {"relative": ("", {}), "literal": ("-eps0lit", {"eps0_relative": False})},
        "accuracy threshold (SPEC 8.1): relative eps0 = 0.005 x 1000 = 5 (default), "
        "literal: eps0 = 0.005",
    ),
    # SPEC 2.7: spiking membranes persist within a TCS trial; "reset" is an ablation (fresh
    # membranes at every evaluation), offered by the TCS scripts only, for spiking nets only (an
    # MLP has no membranes, so its "-memreset" would repeat its own run).
    "tcs_membranes": Reading(
        "--membranes",
        "persist",
        {"persist": ("", {}), "reset": ("-memreset", {"tcs_membranes": "reset"})},
        "TCS membranes (SPEC 2.7): persist within a trial (default), reset: fresh at every "
        "evaluation (an ablation)",
        tcs_only=True,
        snn_only=True,
    ),
    # SPEC 4.8: a continuing set re-selects its action on the per-action predictions; "member"
    # is an ablation (a roulette over the members, so headcount counts), TCS scripts only.
    "tcs_reselection": Reading(
        "--reselection",
        "action",
        {"action": ("", {}), "member": ("-bymember", {"tcs_reselection": "member"})},
        "TCS re-selection when exploring (SPEC 4.8): per-action predictions (default), member: "
        "a roulette over the members on F x max(p, 0) (an ablation)",
        tcs_only=True,
    ),
    # SPEC 2.4: inputs reach the hidden layer as the spikes of LIF input neurons; "current" is an
    # ablation (the input values are the hidden neurons' input currents), spiking nets only.
    "snn_input": Reading(
        "--snn-input",
        "neurons",
        {"neurons": ("", {}), "current": ("-inputcurrent", {"snn_input": "current"})},
        "spiking inputs (SPEC 2.4): LIF input neurons whose spikes drive the hidden layer "
        "(default), current: the input values drive it directly (an ablation)",
        snn_only=True,
    ),
    "explore_selection": _explore_reading(),
}


def add_reading_options(ap: argparse.ArgumentParser, tcs: bool = False) -> None:
    """One option per `READINGS` entry (the `tcs_only` ones only with `tcs`), each also taking
    'both' (run every option side by side; a non-default option's configurations get its
    suffix)."""
    for dest, r in READINGS.items():
        if (r.tcs_only and not tcs) or (r.xcs_only and tcs):
            continue
        suffixes = ", ".join(f"{k}: '<name>{v[0]}'" for k, v in r.options.items())
        ap.add_argument(
            r.flag,
            choices=[*r.options, "both"],
            default=r.default,
            dest=dest,
            help=f"{r.help}; both: run each ({suffixes})",
        )


def add_phi_option(ap: argparse.ArgumentParser) -> None:
    """`--phi`: eq. 7's reward discount per unit of t_t, an ablation of the paper's value (0 makes
    the goal's payoff the same however late in the trial it comes). Left out, every configuration
    keeps its own (the paper's 0.45 in Sects. 8-9); given, `driver.run_profile` sets it on every
    TCS configuration (`driver.with_phi`)."""
    ap.add_argument(
        "--phi",
        type=float,
        default=None,
        help="TCS reward discount per unit of t_t, eq. 7 (default: the paper's 0.45; "
        "others are an ablation, kept in the settings)",
    )


def reading_variants(args, net: str = "snn") -> list[tuple[str, dict]]:
    """(config-name suffix, XCSFConfig overrides) for every combination of the readings the
    command line asked for, the default combination first. For an MLP `net` the `snn_only`
    readings keep their defaults (their other options would only repeat the same run)."""
    variants = [("", {})]
    for dest, r in READINGS.items():
        chosen = r.default if r.snn_only and net != "snn" else getattr(args, dest, r.default)
        keys = list(r.options) if chosen == "both" else [chosen]
        variants = [
            (suffix + r.options[k][0], {**over, **r.options[k][1]})
            for suffix, over in variants
            for k in keys
        ]
    return variants


def experiment_parser(
    doc: str | None, quick_help: str, paper_help: str, population: bool = False
) -> argparse.ArgumentParser:
    """The options every experiment script shares: --quick/--paper, --seeds, --first-seed,
    --trials, --out, --force, --no-progress, --snapshot-every; with `population`, also --N and
    --max-hidden (the learner's population size and hidden-neuron cap, overriding the profile's)
    and the ablations --eps0-abs and --mu-max. Scripts add their own on top."""
    ap = argparse.ArgumentParser(description=doc, formatter_class=argparse.RawTextHelpFormatter)
    prof = ap.add_mutually_exclusive_group()
    prof.add_argument("--quick", action="store_true", help=f"{quick_help} (default)")
    prof.add_argument("--paper", action="store_true", help=paper_help)
    ap.add_argument("--seeds", type=int, help="number of seeds (F..F+S-1)")
    ap.add_argument(
        "--first-seed",
        type=int,
        default=0,
        dest="first_seed",
        help="first seed F (default 0): run seeds one machine at a time, into separate folders",
    )
    ap.add_argument("--trials", type=int, help="explore + exploit trials per seed")
    ap.add_argument("--out", type=Path, help="results folder")
    ap.add_argument("--force", action="store_true", help="rerun finished configurations")
    ap.add_argument("--no-progress", action="store_true")
    ap.add_argument(
        "--snapshot-every",
        type=int,
        dest="snapshot_every",
        metavar="K",
        help="also keep the run's checkpoint at every K explore + exploit trials, in "
        "<out>/snapshots/<name>.trial<N>.ckpt (to look inside or replay the population of "
        "that point)",
    )
    if population:
        ap.add_argument("--N", type=int, help="population size")
        ap.add_argument("--max-hidden", type=int, dest="max_hidden", help="hidden-neuron cap")
        ap.add_argument(
            "--eps0-abs",
            type=float,
            dest="eps0_abs",
            help="an ablation: the accuracy threshold eps0 in payoff units, for every "
            "configuration (default: SPEC 8.1's 0.005 x 1000 = 5)",
        )
        ap.add_argument(
            "--mu-max",
            type=float,
            dest="mu_max",
            help="an ablation: the ceiling of the self-adaptive mutation rate mu, at birth and "
            "after each self-adaptation step, for every configuration (default: SPEC 3.2's 1)",
        )
    return ap
