"""Every notebook in notebooks/ runs headless (nbclient) on a results folder made here, in the
format its experiment writes, and fails on any error.

The results are synthetic but written by the experiment scripts' own writers (grid_nxcsf's
`summarise_config` and `save_curves`, grid_qlearning's), so the notebooks read the real layout.
Under TCS the curves also hold `exploit_formations` (SPEC 4.10). One slow test runs a tiny real
grid_nxcsf experiment instead, in a fresh kernel; the others share one kernel, its namespace
reset before each notebook.
"""

import dataclasses
import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import nbformat
import numpy as np
import pytest
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError
from nbformat.v4 import new_code_cell

import envs
from experiments import grid_nxcsf, grid_qlearning
from experiments.common import write_json
from jaxlcs import tcs as tcs_rules
from jaxlcs.baselines import qlearning
from jaxlcs.config import XCSFConfig
from jaxlcs.population import random_networks
from jaxlcs.runner import STAT_NAMES, Run

ROOT = Path(__file__).resolve().parents[2]
NOTEBOOKS = ROOT / "notebooks"
FAMILIES = {  # notebook -> (configs, TCS curves)
    "grid_nxcsf": (["snn", "mlp"], False),
    "grid_tcs": (["snn", "mlp"], True),
    "grid_tcs_small_step": (["step0.05", "step0.005"], True),
    "mountain_car": (["snn"], True),
    "khepera": (["snn"], True),
}
# Notebooks given a population checkpoint to look inside (the others show they skip without one).
CHECKPOINTS = {"grid_nxcsf": "gridworld"}
DROPS = {"khepera"}  # notebooks that also draw each configuration's drops (plots.plot_drops)
SEEDS, EXPLOIT, RECORDS = 2, 60, 6


def fake_run_results(net: str, tcs: bool, rng: np.random.Generator) -> dict:
    """What `Run.results()` returns, with made-up numbers."""
    seeds = []
    for s in range(SEEDS):
        curves = {
            "explore_steps": rng.integers(5, 200, EXPLOIT),
            "exploit_steps": np.maximum(200 * np.exp(-np.arange(EXPLOIT) / 15), 18).round(),
            "probe_steps": rng.integers(28, 60, EXPLOIT),
            "probe_opt": np.full(EXPLOIT, 28),
            "probe_optimal": rng.random(EXPLOIT) < 0.5,
            "stats_trial": np.arange(1, RECORDS + 1) * 50,
            **{n: rng.random(RECORDS) for n in STAT_NAMES},
        }
        if tcs:  # formations = 1 + the drops of the set in control (SPEC 4.5-4.7)
            drops = {f"exploit_{r}": rng.integers(0, 3, EXPLOIT) for r in tcs_rules.DROPS}
            curves.update(drops, exploit_formations=1 + sum(drops.values()))
        seeds.append(
            {
                "seed": s,
                "curves": curves,
                "final": {n: float(curves[n][-1]) for n in STAT_NAMES},
                "time_to_stability": 40 + s,
                "stabilised": s == 0,
                **{k: 0 for k in ("ga_events", "growth_refused", "removal_refused")},
                "cover_failures": 0,
            }
        )
    config = dataclasses.asdict(XCSFConfig(net="mlp" if net == "mlp" else "snn", tcs=tcs))
    env_params = dataclasses.asdict(envs.make("gridworld")[1])
    return {"env": "gridworld", "env_params": env_params, "config": config,
            "n_trials": 2 * EXPLOIT, "probes": True, "record_every": 50, "wall_time": 1.0,
            "steps_taken": 100, "seeds": seeds}  # fmt: skip


def write_nxcsf_format(folder: Path, name: str, configs, tcs: bool) -> None:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(0)
    summary = {"experiment": name, "profile": "test", "configs": {}}
    for c in configs:
        results = fake_run_results(c, tcs, rng)
        grid_nxcsf.save_curves(folder / f"{c}_curves.npz", results)
        summary["configs"][c] = grid_nxcsf.summarise_config(results)
    write_json(folder / "summary.json", summary)


def write_qlearning_format(folder: Path) -> None:
    folder.mkdir(parents=True)
    rng = np.random.default_rng(1)
    summary = {"experiment": "grid_qlearning", "profile": "test", "configs": {}}
    for step in (0.05, 0.005):
        fields = [f.name for f in dataclasses.fields(qlearning.PairRecord)]
        curves = qlearning.PairRecord(
            **{f: rng.integers(18, 200, (SEEDS, EXPLOIT)) for f in fields}
        )
        res = qlearning.QLearningResult(
            seeds=np.arange(SEEDS),
            curves=curves,
            q=np.zeros((SEEDS, 1, 4)),
            stability=np.array([82, -1]),
            stabilised=np.array([True, False]),
        )
        cfg = qlearning.QLearningConfig()
        _, params = envs.make(grid_qlearning.GRIDS[step])
        name = grid_qlearning.config_name(step, cfg, params)
        grid_qlearning.save_curves(folder / f"{name}_curves.npz", res)
        summary["configs"][name] = {
            "step": step,
            "n_trials": 2 * EXPLOIT,
            "seeds": list(range(SEEDS)),
            "stabilised": res.stabilised,
            "metrics": grid_qlearning.summarise_result(res),
        }
    write_json(folder / "summary.json", summary)


def write_checkpoint(path: Path, env: str, env_params=None, **config) -> None:
    """A Run checkpoint whose population is random networks in every slot (as covering makes
    them), so the notebooks can look inside one without a training run."""
    config = XCSFConfig(**{"net": "snn", "N": 16, "max_hidden": 3, **config})
    run = Run(env, config, seeds=[0], n_trials=2, env_params=env_params)
    pop = run.state.pop

    @jax.jit
    def fill(key):
        nets, rates = random_networks(key, pop.capacity, config, run.n_inputs)
        c = pop.capacity
        return jax.tree.map(
            lambda a: a[None], (nets, rates, jnp.ones(c, bool), jnp.ones(c, jnp.int32))
        )

    nets, rates, alive, num = fill(jax.random.PRNGKey(0))
    fitness = jnp.full(alive.shape, 0.5)
    run.state = run.state.replace(
        pop=pop.replace(net=nets, rates=rates, alive=alive, num=num, fitness=fitness)
    )
    run.save(path)


def make_results(tmp_path: Path, notebook: str, checkpoint_env: str | None = None) -> Path:
    folder = tmp_path / notebook
    if notebook == "grid_qlearning":
        write_qlearning_format(folder)
    else:
        configs, tcs = FAMILIES[notebook]
        write_nxcsf_format(folder, notebook, configs, tcs)
    if checkpoint_env:
        write_checkpoint(folder / f"{FAMILIES[notebook][0][0]}.ckpt", checkpoint_env)
    return folder


def client_for(nb) -> NotebookClient:
    return NotebookClient(
        nb, timeout=180, kernel_name="python3", resources={"metadata": {"path": str(NOTEBOOKS)}}
    )


def kernel_env() -> dict:
    """The kernel runs in notebooks/, as Jupyter would; the checkout goes first on its path so it
    imports this tree's packages whatever is installed."""
    path = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path}


@pytest.fixture(scope="module")
def kernel():
    """One kernel for the module's notebooks (a kernel's start and imports cost seconds each);
    `execute` clears its namespace before every notebook."""
    client = client_for(nbformat.v4.new_notebook())
    with client.setup_kernel(env=kernel_env()):
        yield client


def execute(notebook: str, kernel: NotebookClient | None = None, **params):
    """Run a notebook with `params` set after its parameters cell, in `kernel` after a namespace
    reset, or in a fresh kernel; returns the executed notebook. Raises CellExecutionError."""
    nb = nbformat.read(NOTEBOOKS / f"{notebook}.ipynb", as_version=4)
    i = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
    nb.cells.insert(i + 1, new_code_cell("\n".join(f"{k} = {v!r}" for k, v in params.items())))
    if kernel is None:
        client_for(nb).execute(env=kernel_env())
        return nb
    nb.cells.insert(0, new_code_cell("%reset -f"))
    kernel.nb = nb
    for index, cell in enumerate(nb.cells):
        kernel.execute_cell(cell, index)
    return nb


def outputs(nb, kind: str) -> list:
    return [
        o for c in nb.cells if c.cell_type == "code" for o in c.outputs if kind in o.get("data", {})
    ]


def test_notebooks_are_saved_without_outputs():
    names = {p.stem for p in NOTEBOOKS.glob("*.ipynb")}
    assert names == {*FAMILIES, "grid_qlearning", "quickstart"}
    for name in names:
        nb = nbformat.read(NOTEBOOKS / f"{name}.ipynb", as_version=4)
        nbformat.validate(nb)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert all(c.outputs == [] and c.execution_count is None for c in code), name
        assert "parameters" in code[0].metadata.get("tags", []), name


def run_and_count_figures(tmp_path, notebook, checkpoint_env=None, kernel=None):
    folder = make_results(tmp_path, notebook, checkpoint_env)
    nb = execute(notebook, kernel, RESULTS=str(folder), RESOLUTION=8)
    configs = FAMILIES.get(notebook, (["a", "b"], False))[0]
    inspect = 3 if checkpoint_env else 0  # policy map, action set, spike raster
    drops = len(configs) if notebook in DROPS else 0
    assert len(outputs(nb, "image/png")) == len(configs) + inspect + drops
    if notebook in DROPS:  # a run without --snapshot-every: the snapshot cell says so
        assert "has no snapshots/" in stream_text(nb)
    assert any("| metric |" in o["data"]["text/markdown"] for o in outputs(nb, "text/markdown"))


@pytest.mark.parametrize("notebook", [*FAMILIES, "grid_qlearning"])
def test_notebook_runs_on_its_results(tmp_path, notebook, kernel):
    run_and_count_figures(tmp_path, notebook, CHECKPOINTS.get(notebook), kernel)


@pytest.mark.slow
def test_mountain_car_notebook_looks_inside_a_population(tmp_path):
    run_and_count_figures(tmp_path, "mountain_car", "mountain-car")


def test_missing_results_folder_fails_with_its_command(tmp_path, kernel):
    with pytest.raises(CellExecutionError, match=r"does not exist.*experiments.grid_tcs --quick"):
        execute("grid_tcs", kernel, RESULTS=str(tmp_path / "nowhere"))


@pytest.mark.slow
def test_grid_nxcsf_notebook_on_a_tiny_real_run(tmp_path):
    out = tmp_path / "grid_nxcsf"
    tiny = ["--trials", "20", "--seeds", "2", "--N", "50", "--max-hidden", "4", "--no-progress"]
    grid_nxcsf.main([*tiny, "--out", str(out)])
    assert json.loads((out / "summary.json").read_text())["configs"].keys() == {"snn", "mlp"}
    assert (out / "snn.final.ckpt").exists()  # the script keeps its final populations
    nb = execute("grid_nxcsf", RESULTS=str(out))
    # The four-panel figure of each net, then policy map, action set and spike raster of "snn".
    assert len(outputs(nb, "image/png")) == 5


def test_quickstart_notebook_runs_the_readme_example(tmp_path, kernel):
    nb = nbformat.read(NOTEBOOKS / "quickstart.ipynb", as_version=4)
    example = nb.cells[2].source
    literal = (
        example.replace("N=N", "N=200")
        .replace("seeds=SEEDS", "seeds=4")
        .replace("trials=TRIALS", "trials=300")
        .replace("results.save(OUT)", 'results.save("corridor.npz")')
    )
    assert literal in (ROOT / "README.md").read_text()  # the README shows this very code
    nb = execute("quickstart", kernel, N=40, SEEDS=2, TRIALS=20, OUT=str(tmp_path / "c.npz"))
    assert len(outputs(nb, "image/png")) == 1
    assert "(2, 10)" in stream_text(nb)  # the printed [S, T] shape of the exploit curve


def stream_text(nb) -> str:
    return "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.outputs)


@pytest.mark.slow
def test_khepera_notebook_replays_the_policy_against_the_reference(tmp_path, kernel):
    from envs.khepera import KheperaParams

    folder = make_results(tmp_path, "khepera")
    ckpt = tmp_path / "kh.ckpt"
    write_checkpoint(ckpt, "khepera", KheperaParams(max_steps=15), tcs=True, timeout=200)
    nb = execute("khepera", kernel, RESULTS=str(folder), CHECKPOINT=str(ckpt), POLICY_TRIALS=1)
    text = stream_text(nb)
    assert text.count("greedy policy over 1 replayed trials per seed") == 2
    assert "membranes persist" in text and "membranes reset" in text
    # Without POLICY_TRIALS the cell says how to ask for the replay.
    nb = execute("khepera", kernel, RESULTS=str(folder), CHECKPOINT=str(ckpt))
    assert "POLICY_TRIALS = 0" in stream_text(nb)
    # Without a checkpoint, the inspection cell says so once and the policy cell stays quiet.
    nb = execute("khepera", kernel, RESULTS=str(folder), POLICY_TRIALS=1)
    text = stream_text(nb)
    assert text.count("No population checkpoint") == 1 and "replayed trials" not in text
