"""jaxlcs.plots on synthetic curves, summaries and random populations."""

import dataclasses
import functools
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from matplotlib.figure import Figure

from jaxlcs import metrics, plots, snn, tcs, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import empty, random_networks
from jaxlcs.runner import STAT_NAMES


def curves(seeds=2, exploit=40, records=4, tcs=False):
    rng = np.random.default_rng(0)
    c = {
        "exploit_steps": rng.integers(10, 200, (seeds, exploit)).astype(float),
        "stats_trial": np.tile(np.arange(1, records + 1) * 50, (seeds, 1)),
        **{n: rng.random((seeds, records)) for n in STAT_NAMES},
    }
    if tcs:
        c["exploit_formations"] = rng.integers(1, 6, (seeds, exploit)).astype(float)
    return c


def summary_entry(values):
    return {"metrics": {k: metrics.summarise(v) for k, v in values.items()}}


def test_block_mean_and_trial_positions():
    v = np.array([[1.0, 2.0, 3.0, 4.0, 5.0]])
    np.testing.assert_allclose(plots.block_mean(v, 2), [[1.5, 3.5, 5.0]])
    # exploit trials 0..3 are trials 1, 3, 5, 7: blocks of two centre at 2 and 6
    np.testing.assert_allclose(plots.exploit_trials(4, 2), [2.0, 6.0])
    with pytest.raises(ValueError, match="window"):
        plots.block_mean(v, 0)


def axis_texts(fig):
    return [t.get_text() for ax in fig.axes for t in ax.texts]


def test_panels_full_tcs_and_missing(tmp_path):
    fig = plots.plot_panels(curves(), title="snn", optimum=18.6)
    assert isinstance(fig, Figure) and len(fig.axes) == 4
    assert not any("not recorded" in t for t in axis_texts(fig))
    assert len(fig.axes[2].get_lines()) == 4  # mu psi omega tau
    tcs = plots.plot_panels(curves(tcs=True), optimum=2.0)
    assert len(tcs.axes) == 5  # discrete steps on a second y axis
    assert tcs.axes[0].get_ylabel().startswith("[M] formations")
    bare = plots.plot_panels({"exploit_steps": np.ones((1, 10))})
    assert sum("not recorded" in t for t in axis_texts(bare)) == 3
    assert plots.save(bare, tmp_path / "f" / "x.png").stat().st_size > 0


def test_steps_figures_use_recorded_optimum(tmp_path):
    c = {"exploit_steps": np.full((2, 8), 30.0), "exploit_optimal_steps": np.full((2, 8), 18.0)}
    ax = plots.steps_figure(c).axes[0]
    np.testing.assert_allclose(ax.get_lines()[-1].get_ydata(), 18.0)
    exp = plots.Experiment(tmp_path, {"configs": {"a": {}}}, {"a": c})
    assert len(plots.plot_steps_compared(exp, optimum=18.6).axes[0].get_lines()) == 2


def test_drops_figure_splits_the_formations_and_gives_rates_per_1000_steps():
    rng = np.random.default_rng(3)
    seeds, exploit, window = 2, 12, 4
    drops = {r: rng.integers(0, 5, (seeds, exploit)).astype(float) for r in tcs.DROPS}
    c = curves(seeds, exploit, tcs=True)
    c["exploit_formations"] = 1 + sum(drops.values())  # SPEC 4.5-4.7: 1 + the drops
    c.update({f"exploit_{r}": d for r, d in drops.items()})
    fig = plots.plot_drops(c, window, title="t")
    left, right = fig.axes

    def per_block(a):  # [S, T] -> block means of `window` trials, mean over seeds
        return a.reshape(seeds, exploit // window, window).mean(axis=(0, 2))

    np.testing.assert_allclose(left.get_lines()[0].get_ydata(), per_block(c["exploit_formations"]))
    steps = per_block(c["exploit_steps"])
    assert [ln.get_label() for ln in right.get_lines()] == [plots.DROP_LABELS[r] for r in tcs.DROPS]
    for line, r in zip(right.get_lines(), tcs.DROPS, strict=True):
        np.testing.assert_allclose(line.get_ydata(), 1000 * per_block(drops[r]) / steps)
    np.testing.assert_allclose(line.get_xdata(), plots.exploit_trials(exploit, window))
    del c["exploit_drop_forced"]
    with pytest.raises(ValueError, match="exploit_drop_forced"):
        plots.plot_drops(c)
    with pytest.raises(ValueError, match="window"):
        plots.plot_drops({**c, "exploit_drop_forced": drops["drop_forced"]}, 0)


def test_comparison_table_p_values_and_paper_columns():
    a = {"stability": [100.0, None, 300.0], "mutation": [0.1, 0.2, 0.3]}
    b = {"stability": [400.0, 500.0, 700.0], "mutation": [0.5, 0.6, 0.4]}
    summary = {"configs": {"mlp": summary_entry(a), "snn": summary_entry(b)}}
    paper = {"mutation": {"mlp": 0.45, "snn": 0.108, "p": 8.6e-10}}
    t = plots.comparison_table(summary, paper)
    assert t.header == [
        "metric",
        "mlp (ours)",
        "snn (ours)",
        "mlp (paper)",
        "snn (paper)",
        "p (ours)",
        "p (paper)",
    ]
    stab, mut = t.rows
    assert stab[1].endswith("(2/3 stable)") and stab[2].endswith("(3/3 stable)")
    p = metrics.ttest(a["mutation"], b["mutation"])[1]
    assert mut[3:] == ["0.45", "0.108", f"{p:.3g}", "8.6e-10"]
    assert "| mutation | 0.2 ± 0.1 |" in t.markdown() and "mutation" in str(t)
    lone = plots.comparison_table(summary, configs=["snn"], columns=["mutation"])
    assert lone.header == ["metric", "snn (ours)"]


def test_paper_numbers_from_modules_and_fallback():
    assert plots.paper_numbers("grid_nxcsf")["mutation"]["p"] == 8.6e-10
    summary = {"configs": {"s": {"step": 0.05}, "t": {"step": 0.005}}}
    q = plots.paper_numbers("grid_qlearning", summary)
    assert q["stability"] == {"s": 82.6}
    assert q["final_exploit_steps"]["t"] == "> 400 (opt 181.4)"
    assert plots.paper_numbers("no_such_experiment") == {}


def test_load_experiment_and_missing_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match="make it with `python -m x`"):
        plots.load_experiment(tmp_path / "nope", hint="python -m x")
    (tmp_path / "summary.json").write_text(json.dumps({"configs": {"snn": {}, "mlp": {}}}))
    np.savez(tmp_path / "snn_curves.npz", **curves())
    exp = plots.load_experiment(tmp_path)
    assert exp.configs == ["snn", "mlp"] and exp.curves["mlp"] == {}
    assert exp.curves["snn"]["exploit_steps"].shape == (2, 40)


@functools.cache
def random_population(net="snn", env="gridworld", n_inputs=2, seed=0):
    """Every slot alive with a random network (as covering makes them) and random predictions.
    Cached: the population and the kernels compiled for it serve every test."""
    config = XCSFConfig(net=net, N=24, max_hidden=3)

    @jax.jit  # eager, these few ops take seconds
    def build(key):
        pop = empty(config, n_inputs, len(plots.ACTION_NAMES[env]))
        k_net, k_w, k_f = jax.random.split(key, 3)
        nets, rates = random_networks(k_net, pop.capacity, config, n_inputs)
        c = pop.capacity
        return pop.replace(
            net=nets,
            rates=rates,
            pred_w=jax.random.uniform(k_w, pop.pred_w.shape, maxval=100.0),
            fitness=jax.random.uniform(k_f, (c,), minval=0.1),
            num=jnp.arange(1, c + 1, dtype=jnp.int32),
            alive=jnp.ones((c,), bool),
        )

    pop = build(jax.random.PRNGKey(seed))
    return plots.Inspect(plots.seed_population(jax.tree.map(lambda a: a[None], pop)), config, env)


@pytest.mark.parametrize("net,env", [("snn", "gridworld"), ("mlp", "mountain-car")])
def test_policy_map_agrees_with_action_sets(net, env):
    insp = random_population(net, env)
    pm = plots.policy_map(insp, resolution=6)
    assert pm["actions"].shape == (6, 6)
    assert set(np.unique(pm["actions"])) <= set(range(-1, len(plots.ACTION_NAMES[env])))
    x = np.array([(0 + 0.5) / 6, (3 + 0.5) / 6])
    aset = plots.action_set(insp, x)
    assert aset["action"] == pm["actions"][3, 0]
    if aset["action"] >= 0:
        table = xcsf.decode_table(env)
        pop = jax.tree.map(jnp.asarray, insp.pop)
        match_and_act = jax.jit(xcsf.match_and_act, static_argnums=4)
        match, act = match_and_act(pop.net, pop.alive, jnp.asarray(x), table, insp.config)
        assert np.all(np.asarray(match)[aset["indices"]])
        assert np.all(np.asarray(act)[aset["indices"]] == aset["action"])
        nums = np.asarray(insp.pop.num)[aset["indices"]]
        assert np.all(np.diff(nums) <= 0)
    if env == "mountain-car":
        assert pm["extent"] == (-1.2, 0.6, -0.07, 0.07)
    assert len(plots.plot_policy_map(insp, resolution=6).axes) >= 2


def test_empty_population_matches_nothing():
    insp = random_population("snn", "gridworld")
    insp = dataclasses.replace(insp, pop=insp.pop.replace(alive=np.zeros_like(insp.pop.alive)))
    assert np.all(plots.policy_map(insp, resolution=6)["actions"] == -1)
    fig = plots.plot_action_set(insp, [0.5, 0.5])
    assert "no classifier matches this input" in axis_texts(fig)


def test_spike_trace_matches_rollout_and_raster():
    insp = random_population("snn", "gridworld")
    x = [0.3, 0.8]
    params = snn.SNNParams.from_config(insp.config)
    state = snn.initial_state(len(insp.pop.num), 2, 3, params.c_ini)
    counts = jax.vmap(snn.rollout, (0, None, 0, None))(insp.pop.net, jnp.asarray(x), state, params)[
        0
    ]
    for i in range(4):
        net = jax.tree.map(lambda a, i=i: a[i], insp.pop.net)
        tr = plots.spike_trace(net, x, insp.config)
        np.testing.assert_array_equal(tr["counts"], np.asarray(counts[i]))
        assert tr["spikes"].shape == (insp.config.window, 2 + 3 + 3)
    fig = plots.plot_spike_raster(insp, x)
    assert "classifier #" in fig.axes[0].get_title()
    with pytest.raises(ValueError, match="spiking"):
        plots.plot_spike_raster(dataclasses.replace(insp, config=XCSFConfig(net="mlp")), x)


def test_a_state_of_the_wrong_length_is_refused_naming_both():
    # e.g. the Khepera notebook's six-input STATE on an eight-input bump-inputs population
    insp = random_population("snn", "gridworld")
    for call in (plots.action_set, plots.plot_action_set, plots.plot_spike_raster):
        with pytest.raises(ValueError, match=r"state must be 2 inputs .* got shape \(3,\)"):
            call(insp, [0.3, 0.8, 0.1])
    with pytest.raises(ValueError, match=r"got shape \(1, 2\)"):
        plots.plot_spike_raster(insp, [[0.3, 0.8]], index=0)


def test_draw_network_draws_enabled_links_only():
    insp = random_population("snn", "gridworld")
    fig = Figure()
    ax = fig.subplots()
    row = jax.tree.map(lambda a: np.asarray(a[0]), insp.pop.net)
    plots.draw_network(ax, row, 2, "snn")
    assert len(ax.patches) == int(row.enabled.sum())
    assert len(ax.collections) == 2 + int(row.node_alive.sum()) + 3  # one scatter per node
