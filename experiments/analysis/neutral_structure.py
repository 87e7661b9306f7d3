"""What the GA's operators alone do to network structure: a no-selection baseline for the
neurons, connectivity and rate columns of the paper's tables.

    python -m experiments.analysis.neutral_structure results/grid_tcs-n1000/summary.json
    python -m experiments.analysis.neutral_structure --net snn --max-hidden 8 \\
        --generations 7 14 28 60

Each of `--lineages` lineages starts from a network as covering makes it (SPEC 2.8) and is copied
and mutated (`jaxlcs.ga.mutate`: SPEC 3.2-3.5, the config's [A] readings) once per generation,
with no selection, deletion or merging. The structure statistics are the runs' own
(`jaxlcs.population.population_stats`, averages over lineages as over macroclassifiers).

Given summary.json files, every configuration in them is compared with its own neutral baseline:
same config and inputs, and as many generations as the run's GA made offspring per population
slot, 2 * ga_events / N per seed. That is a lineage's depth if every offspring's parent were a
uniformly drawn classifier; fitness-proportionate parents from small sets make surviving
lineages deeper, so the baseline is also given at `--deep` times that depth (default 10). Neuron
counts and connectivity settle within a few generations and barely differ between the two;
rates keep falling with depth (toward ~0.13, the mean of a log-uniform walk between the floor
and 1), so a run's rate counts as selected down only if it is below both. A run statistic far
from its baseline is shaped by selection; one at its baseline is drift. Prints a table and writes
the figures as JSON (default: beside each summary, neutral_structure.json; with flags only, under
results/neutral_structure/).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import envs
from experiments.common import format_table, require_at_least, write_json
from jaxlcs import ga
from jaxlcs.config import XCSFConfig
from jaxlcs.population import Population, population_stats, random_networks, weights_hash

# summary.json metric -> population_stats key
COMPARED = {"neurons": "connected", "connectivity": "connectivity", "mutation": "mu"}
RATES = ("mu", "psi", "omega", "tau")
# Compiled once: run eagerly, op by op, these two cost seconds per call.
_covering = jax.jit(random_networks, static_argnums=(1, 2, 3))
_stats = jax.jit(population_stats, static_argnums=(1, 2))


def _as_population(genomes: Sequence[ga.Genome], n_inputs: int) -> Population:
    """Lineages as a population of macroclassifiers of numerosity 1 (for `population_stats`)."""
    net, rates = ga.stack_genomes(genomes)
    n = len(genomes)
    zeros = jnp.zeros((n,), jnp.float32)
    net = jax.tree.map(jnp.asarray, net)
    return Population(
        net=net,
        rates=jnp.asarray(rates),
        pred_w=jnp.zeros((n, n_inputs + 1), jnp.float32),
        error=zeros,
        fitness=zeros,
        exp=zeros,
        ts=zeros,
        as_size=zeros,
        num=jnp.ones((n,), jnp.int32),
        alive=jnp.ones((n,), bool),
        whash=weights_hash(net.weights),
    )


def neutral_lineages(
    config: XCSFConfig,
    n_inputs: int,
    generations: Sequence[int],
    n_lineages: int = 1000,
    seed: int = 0,
) -> dict[int, dict[str, float]]:
    """Structure statistics of `n_lineages` unselected lineages after each of `generations`
    (0: the covering distribution itself). Returns {generation: population_stats as floats}."""
    require_at_least("n_lineages", n_lineages, 1)
    if not generations or min(generations) < 0:
        raise ValueError(f"generations must be non-empty and >= 0, got {list(generations)}")
    net, rates = jax.device_get(_covering(jax.random.PRNGKey(seed), n_lineages, config, n_inputs))
    genomes = [ga.genome_from_rows(net, rates, i) for i in range(n_lineages)]
    rng = np.random.default_rng(seed)
    wanted = sorted(set(int(g) for g in generations))
    out = {}
    for g in range(wanted[-1] + 1):
        if g > 0:
            genomes = [ga.mutate(rng, x, config, n_inputs)[0] for x in genomes]
        if g in wanted:
            stats = _stats(_as_population(genomes, n_inputs), config.net, n_inputs)
            out[g] = {k: float(v) for k, v in stats.items()}
    return out


def run_generations(entry: dict) -> list[float]:
    """Per seed of a summary.json configuration: offspring per population slot, 2 ga_events / N."""
    n = entry["config"]["N"]
    return [2.0 * e / n for e in entry["counters"]["ga_events"]]


def compare(
    entry: dict,
    n_lineages: int = 1000,
    seed: int = 0,
    curves: dict | None = None,
    env_name: str | None = None,
    deep: int = 10,
) -> dict:
    """One finished configuration (a summary.json "configs" entry) against its neutral baseline
    at the mean generation depth of its seeds. `curves` (its saved curves, optional) supplies the
    run's final psi, omega and tau, which the summary's metrics lack. `env_name` stands in for
    an entry written before summaries recorded their env. The baseline is also taken `deep` times
    deeper (see the module docstring)."""
    config = XCSFConfig.from_dict(entry["config"])
    env_name = entry.get("env", env_name)
    if env_name is None:
        raise ValueError("the summary entry records no env (an old summary): pass --env NAME")
    env, _ = envs.make(env_name)
    depth = run_generations(entry)
    g = int(round(float(np.mean(depth))))
    g_deep = max(g, 1) * deep
    base = neutral_lineages(config, env.obs_size, [0, g, g_deep], n_lineages, seed)
    finals = {m: entry["metrics"][m]["mean"] for m in COMPARED}
    for rate in RATES[1:]:
        has = curves is not None and rate in curves
        finals[rate] = float(np.mean(np.asarray(curves[rate])[:, -1])) if has else None
    rows = {
        name: {
            "run": finals[name],
            "neutral": base[g][key],
            "neutral_deep": base[g_deep][key],
            "covering": base[0][key],
        }
        for name, key in [*COMPARED.items(), *((r, r) for r in RATES[1:])]
    }
    return {
        "generations_per_seed": depth,
        "generations": g,
        "deep_generations": g_deep,
        "lineages": n_lineages,
        "rows": rows,
    }


def _fmt(v) -> str:
    return "" if v is None else f"{v:.3g}"


def _report_summary(
    path: Path, n_lineages: int, seed: int, out: Path | None, env_name: str | None, deep: int
) -> dict:
    summary = json.loads(path.read_text())
    result = {}
    for name, entry in summary["configs"].items():
        curves_file = path.parent / f"{name}_curves.npz"
        curves = dict(np.load(curves_file)) if curves_file.is_file() else None
        r = compare(entry, n_lineages, seed, curves, env_name, deep)
        result[name] = r
        print(
            f"{path.parent.name}/{name}: {entry.get('env', env_name)}, "
            f"{r['generations']} generations "
            f"(per seed {', '.join(f'{d:.1f}' for d in r['generations_per_seed'])})"
        )
        rows = [
            [m, *(_fmt(v[k]) for k in ("run", "neutral", "neutral_deep", "covering"))]
            for m, v in r["rows"].items()
        ]
        header = ["statistic", "run (final)", "neutral", f"neutral x{deep}", "at covering"]
        print(format_table(header, rows))
    write_json(out or path.parent / "neutral_structure.json", result)
    return result


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("summaries", nargs="*", type=Path, help="summary.json files to compare")
    ap.add_argument("--net", choices=["snn", "mlp"], default="snn")
    ap.add_argument("--max-hidden", type=int, default=8, dest="max_hidden")
    ap.add_argument("--inputs", type=int, default=2, help="network inputs (the grid's 2)")
    ap.add_argument(
        "--connection-selection",
        choices=["per_link", "per_network"],
        default="per_link",
        dest="connection_selection",
    )
    ap.add_argument("--generations", type=int, nargs="+", default=[0, 7, 14, 28, 60])
    ap.add_argument("--lineages", type=int, default=1000)
    ap.add_argument(
        "--deep", type=int, default=10, help="the deeper baseline, in multiples of a run's depth"
    )
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--env", help="env of summary entries that do not record one (old summaries)")
    ap.add_argument("--out", type=Path, help="JSON output (one summary, or flags only)")
    args = ap.parse_args(argv)
    require_at_least("--lineages", args.lineages, 1)
    require_at_least("--deep", args.deep, 1)
    for p in args.summaries:
        if not p.is_file():
            raise ValueError(f"summary file {p} does not exist")
    if args.summaries:
        if args.out and len(args.summaries) > 1:
            raise ValueError("--out takes one summary file; leave it out to write beside each")
        return {
            str(p): _report_summary(p, args.lineages, args.seed, args.out, args.env, args.deep)
            for p in args.summaries
        }
    config = XCSFConfig(
        net=args.net, max_hidden=args.max_hidden, connection_selection=args.connection_selection
    )
    stats = neutral_lineages(config, args.inputs, args.generations, args.lineages, args.seed)
    keys = ["connected", "hidden", "connectivity", *RATES]
    rows = [[str(g), *(f"{s[k]:.3g}" for k in keys)] for g, s in stats.items()]
    print(f"{args.net}, max_hidden {args.max_hidden}, {args.lineages} lineages, no selection")
    print(format_table(["generation", *keys], rows))
    out = args.out or Path("results/neutral_structure") / f"{args.net}-h{args.max_hidden}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    settings = {k: getattr(args, k) for k in ("net", "max_hidden", "inputs", "lineages", "seed")}
    settings["connection_selection"] = args.connection_selection
    write_json(out, {"settings": settings, "stats": stats})
    return stats


if __name__ == "__main__":
    main(sys.argv[1:])
