"""The batched run: reproducibility, batching, checkpoints, compilation, invariants, learning."""

import dataclasses
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from envs import GridParams
from jaxlcs import tcs, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.population import legal_links, live_links, weights_hash
from jaxlcs.runner import Run, device_count
from tests.jaxlcs.baselines_env import random_policy_steps

SMALL = {"N": 60, "max_hidden": 4, "cover_batch": 64}
# A short trial cap keeps these runs to a few hundred steps; learning is tested on the real cap.
SHORT = GridParams(max_steps=40)


def _cfg(net: str, **kw) -> XCSFConfig:
    return XCSFConfig(net=net, **{**SMALL, **kw})


def _run(cfg: XCSFConfig, seeds, n_trials: int) -> Run:
    return Run("gridworld", cfg, seeds=seeds, n_trials=n_trials, env_params=SHORT)


def _curves(run: Run, i: int) -> dict:
    return {k: list(v) for k, v in run.curves[i].items()}


def _seed_state(run: Run, i: int):
    return jax.tree.map(lambda a: np.asarray(a)[i], jax.device_get(run.state))


def _assert_trees_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


# The default suite keeps the MLP case; the spiking ones are slow (CI runs them).
@pytest.mark.parametrize(
    "net, tcs",
    [
        pytest.param("snn", False, marks=pytest.mark.slow),
        ("mlp", False),
        pytest.param("snn", True, marks=pytest.mark.slow),
    ],
)
def test_seed_alone_equals_seed_in_batch_and_repeats(net, tcs):
    # TCS reinforces once per action set, not per step: a lower theta_GA lets the GA fire here.
    cfg = _cfg(net, tcs=tcs, theta_ga=5.0 if tcs else 50.0)
    batch = _run(cfg, [3, 7], 6)
    batch.run(progress=False)
    alone = _run(cfg, [7], 6)
    alone.run(progress=False)
    again = _run(cfg, [7], 6)
    again.run(progress=False)
    assert _curves(alone, 0) == _curves(again, 0)
    assert _curves(batch, 1) == _curves(alone, 0)
    assert batch.counters["ga_events"][1] == alone.counters["ga_events"][0] > 0
    # The seed in the batch may have run past its budget while others finished; compare the
    # populations of two identical single-seed runs instead, exactly.
    _assert_trees_equal(_seed_state(alone, 0), _seed_state(again, 0))


@pytest.mark.parametrize("tcs", [False, True])
def test_checkpoint_and_resume_equals_uninterrupted(tmp_path, tcs):
    cfg = _cfg("snn", tcs=tcs, theta_ga=5.0 if tcs else 50.0)
    full = _run(cfg, [1, 2], 8)
    full.run(progress=False)
    part = _run(cfg, [1, 2], 8)
    while part.trials_done.min() < 5:
        part.step()
    path = tmp_path / "run.ckpt"
    part.save(path)
    del part
    resumed = Run.load(path)
    pop = jax.device_get(resumed.state.pop)
    np.testing.assert_array_equal(pop.whash, weights_hash(pop.net.weights))
    resumed.run(progress=False)
    assert full.counters["ga_events"].min() > 0
    for i in range(2):
        assert _curves(resumed, i) == _curves(full, i)
    assert resumed.steps_taken == full.steps_taken
    _assert_trees_equal(jax.device_get(resumed.state), jax.device_get(full.state))


def test_load_with_config_changes_replays_the_saved_state_under_an_ablation(tmp_path):
    cfg = _cfg("snn", tcs=True)
    run = _run(cfg, [1], 2)
    run.run(progress=False)
    path = tmp_path / "run.ckpt"
    run.save(path)
    reset = Run.load(path, {"tcs_membranes": "reset", "timeout": 7})
    assert reset.config == dataclasses.replace(cfg, tcs_membranes="reset", timeout=7)
    assert Run.load(path).config == cfg
    _assert_trees_equal(jax.device_get(reset.state), jax.device_get(run.state))
    # Both replay a greedy trial from the same saved state.
    assert len(reset.play(_xy_record)) >= 1
    with pytest.raises(ValueError, match="config_changes may set only .* got N"):
        Run.load(path, {"N": 10})
    with pytest.raises(ValueError, match="tcs_membranes"):
        Run.load(path, {"tcs_membranes": "bogus"})
    # Another env only where inputs, actions and params class match (Khepera's tracked twin is
    # replayed in tests/experiments/test_khepera_policy.py); the saved one's name changes nothing.
    assert Run.load(path, env_name=run.env_name).env_name == run.env_name
    small = Run.load(path, env_name="gridworld-small-step")  # the same inputs, actions, params
    assert (small.trained_on, small.env_name) == ("gridworld", "gridworld-small-step")
    assert len(small.play(_xy_record)) >= 1
    with pytest.raises(ValueError, match="advance: this run was trained on 'gridworld' and "):
        small.step()
    with pytest.raises(ValueError, match="save: .* loaded on 'gridworld-small-step'"):
        small.save(tmp_path / "other.ckpt")
    with pytest.raises(ValueError, match="env_name 'nope' is not registered; known: .*gridworld"):
        Run.load(path, env_name="nope")
    with pytest.raises(ValueError, match="must take 'gridworld''s 2 inputs, 4 actions and Grid"):
        Run.load(path, env_name="mountain-car")


def _xy_record(before, after, out):
    return before.env_state.pos


def test_periodic_checkpoints_print_a_line_without_a_progress_bar(tmp_path, capsys):
    # checkpoint_every=0: a save (and, with the bar off, a line) after every device call.
    path = tmp_path / "run.ckpt"
    run = _run(_cfg("mlp"), [0, 1], 3)
    run.run(progress=False, checkpoint=path, checkpoint_every=0.0, desc="grid test")
    lines = capsys.readouterr().out.splitlines()
    assert lines and all(ln.startswith("grid test: ") for ln in lines)
    counts = [int(ln.split(": ")[1].split(" of ")[0]) for ln in lines]
    assert counts == sorted(counts) and counts[-1] <= 2 * run.total_trials
    assert all(f" of {2 * run.total_trials} trials" in ln for ln in lines)
    assert Run.load(path).trials_done.tolist() == run.trials_done.tolist()
    run = _run(_cfg("mlp"), [0, 1], 3)
    run.run(progress=True, checkpoint=path, checkpoint_every=0.0)  # the bar goes to stderr
    assert capsys.readouterr().out == ""


@pytest.mark.slow
def test_snapshots_hold_the_run_after_every_k_trials_and_change_nothing(tmp_path):
    cfg = _cfg("snn", tcs=True, theta_ga=5.0)
    plain = _run(cfg, [4], 6)
    plain.run(progress=False)
    snap = _run(cfg, [4], 6)
    snap.run(progress=False, snapshot_every=2, snapshot_dir=tmp_path / "s", snapshot_name="x")
    assert sorted(p.name for p in (tmp_path / "s").iterdir()) == [
        f"x.trial{n}.ckpt" for n in (2, 4, 6)
    ]
    assert _curves(snap, 0) == _curves(plain, 0)  # saving changed nothing
    _assert_trees_equal(jax.device_get(snap.state), jax.device_get(plain.state))
    assert plain.counters["ga_events"][0] > 0
    # The snapshot of trial 2 is the state right after trial 2, one step at a time ...
    stepped = _run(cfg, [4], 6)
    while stepped.ee_done[0] < 2:
        stepped.step()
    at2 = Run.load(tmp_path / "s" / "x.trial2.ckpt")
    assert at2.ee_done.tolist() == [2] and at2.trials_done.tolist() == stepped.trials_done.tolist()
    _assert_trees_equal(jax.device_get(at2.state), jax.device_get(stepped.state))
    assert _curves(at2, 0) == _curves(stepped, 0)
    # ... and continuing it is the uninterrupted run; a resumed run saves the snapshots ahead.
    at2.run(progress=False, snapshot_every=2, snapshot_dir=tmp_path / "r", snapshot_name="x")
    assert _curves(at2, 0) == _curves(plain, 0)
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["x.trial4.ckpt", "x.trial6.ckpt"]
    # With several seeds, a snapshot is saved once the slowest has done its trials.
    two = _run(cfg, [4, 5], 4)
    two.run(progress=False, snapshot_every=3, snapshot_dir=tmp_path / "t")
    assert sorted(p.name for p in (tmp_path / "t").iterdir()) == ["run.trial3.ckpt"]
    assert Run.load(tmp_path / "t" / "run.trial3.ckpt").ee_done.min() == 3


def test_snapshot_arguments_are_checked(tmp_path):
    run = _run(_cfg("mlp"), [0], 2)
    with pytest.raises(ValueError, match="snapshot_every must be an integer >= 1 .* got 0"):
        run.run(progress=False, snapshot_every=0, snapshot_dir=tmp_path)
    with pytest.raises(ValueError, match="snapshot_every must be an integer >= 1 .* got 1.5"):
        run.run(progress=False, snapshot_every=1.5, snapshot_dir=tmp_path)
    with pytest.raises(ValueError, match="snapshot_every needs snapshot_dir"):
        run.run(progress=False, snapshot_every=2)
    assert run.trials_done.tolist() == [0]  # refused before any step


def test_goal_curves_tell_goal_from_cap():
    """<kind>_goal: a grid trial ends at the goal or at the cap, never both."""
    # Coarse steps and a 10-move cap (optimum 4 moves), so that both endings occur.
    params = GridParams(step=0.25, goal=1.4, max_steps=10)
    run = Run("gridworld", _cfg("mlp"), seeds=[0, 1], n_trials=12, env_params=params)
    run.run(progress=False)
    for c in run.curves:
        for kind in ("explore", "exploit", "probe"):
            steps, goal = np.asarray(c[f"{kind}_steps"]), np.asarray(c[f"{kind}_goal"], bool)
            assert steps.shape == goal.shape and steps.size > 0
            assert np.all(steps[~goal] == params.max_steps)
            assert np.all(steps[goal] <= params.max_steps)
    goals = np.concatenate([c["explore_goal"] + c["exploit_goal"] for c in run.curves])
    assert goals.any() and not goals.all()


def test_exploit_tcs_counters_agree_with_the_exploit_curves():
    """The exploit-only TCS counters against the per-trial curves recorded at trial end: every
    move after a trial's first resolves the set in control (one reason each), and every drop
    forms one more [M]."""
    cfg = _cfg("snn", tcs=True, theta_ga=5.0, timeout=5)
    run = _run(cfg, [1, 2], 8)
    run.run(progress=False)
    c = run.counters
    for i in range(2):
        steps = np.asarray(run.curves[i]["exploit_steps"])
        formations = np.asarray(run.curves[i]["exploit_formations"])
        resolved = sum(int(c[f"exploit_{r}"][i]) for r in tcs.REASONS)
        drops = sum(int(c[f"exploit_{r}"][i]) for r in tcs.REASONS if r.startswith("drop"))
        assert resolved == np.sum(steps - 1)
        assert drops == np.sum(formations - 1) > 0
        for name in [*tcs.REASONS, "action_switches"]:
            assert 0 <= c[f"exploit_{name}"][i] <= c[name][i]
        # Explore trials resolve sets too, so the totals are larger.
        assert sum(int(c[r][i]) for r in tcs.REASONS) > resolved
        # Trial by trial: each trial's formations are 1 + its drops, per kind of trial, and the
        # per-trial drops add up to the counters (exploit ones, and all kinds together).
        cur = run.curves[i]
        for kind in ("explore", "exploit", "probe"):
            per_trial = np.array([cur[f"{kind}_{r}"] for r in tcs.DROPS])
            assert per_trial.shape == (4, len(cur[f"{kind}_formations"]))
            np.testing.assert_array_equal(1 + per_trial.sum(0), cur[f"{kind}_formations"])
        for r in tcs.DROPS:
            assert sum(cur[f"exploit_{r}"]) == c[f"exploit_{r}"][i]
            every = sum(sum(cur[f"{k}_{r}"]) for k in ("explore", "exploit", "probe"))
            assert every == c[r][i]
    assert tcs.DROPS == ("drop_none_match", "drop_timeout", "drop_roulette", "drop_forced")


@pytest.mark.parametrize("tcs", [False, True])
def test_steps_per_device_call_do_not_change_the_run(tcs):
    # `run` makes up to `steps_per_call` steps per device call, stopping after any trial end or
    # GA event; one step per call is the plain step-by-step loop. Counters are summed on device.
    cfg = _cfg("snn", tcs=tcs, theta_ga=5.0 if tcs else 50.0)
    runs, calls = [], []
    for per_call in (1, 3, 100):
        run = _run(cfg, [1, 2], 6)
        run.steps_per_call = per_call
        advance, n_calls = run._advance, []
        run._advance = lambda *a, f=advance, n=n_calls: n.append(1) or f(*a)
        run.run(progress=False)
        runs.append(run)
        calls.append(len(n_calls))
    one_by_one = runs[0]
    assert calls[0] == one_by_one.steps_taken > 2 * calls[2]
    assert one_by_one.counters["ga_events"].min() > 0
    for run in runs[1:]:
        assert run.steps_taken == one_by_one.steps_taken
        assert {k: list(v) for k, v in run.counters.items()} == {
            k: list(v) for k, v in one_by_one.counters.items()
        }
        for i in range(2):
            assert _curves(run, i) == _curves(one_by_one, i)
        _assert_trees_equal(jax.device_get(run.state), jax.device_get(one_by_one.state))
    with pytest.raises(ValueError, match="max_steps"):
        runs[2].advance(0)


def _trace(before, after, out):
    """What `play` records per step in the test below: a little of every part of a step."""
    return {
        "obs": before.obs,
        "action": after.action,
        "steps": out.steps,
        "done": out.done,
        "formations": after.formations,
        "num": after.pop.num.sum(),
    }


def _not_arrays(before, after, out):
    return "obs"


@pytest.mark.parametrize("net, tcs", [("snn", True), ("mlp", False)])
def test_play_in_one_device_call_equals_play_steps(net, tcs):
    # From the empty populations: the played trials cover as they go, which the copy keeps.
    run = _run(_cfg(net, tcs=tcs), [3, 4], 8)
    before = jax.device_get(run.state)
    for seed_index, key, mode in [(0, 0, xcsf.EXPLOIT), (1, 7, xcsf.EXPLORE)]:
        got = run.play(_trace, seed_index, key, mode)
        steps = list(run.play_steps(seed_index, key, mode))
        want = [jax.device_get(_trace(b, a, o)) for b, a, o in steps]
        assert 1 <= len(want) <= SHORT.max_steps and bool(want[-1]["done"])
        for name, column in got.items():
            np.testing.assert_array_equal(column, np.stack([w[name] for w in want]), err_msg=name)
    _assert_trees_equal(jax.device_get(run.state), before)  # the run's own state is untouched
    assert run._plays[_trace]._cache_size() == 1  # one compilation for every seed, key and mode
    with pytest.raises(ValueError, match="seed_index"):
        run.play(_trace, seed_index=2)
    with pytest.raises(ValueError, match="record"):
        run.play("obs")
    with pytest.raises(ValueError, match="must return arrays"):
        run.play(_not_arrays)


def test_step_kernels_do_not_recompile_after_warmup():
    # A config of its own, so no other test's batch sizes share these compiled functions.
    cfg = _cfg("mlp", N=61)
    run = _run(cfg, [0, 1], 40)
    # Warm up both insertion calls (one for all seeds, `_insert`; one per seed, `_insert_at`),
    # then let the runner pick between them (with 2 seeds: per seed when one seed inserts).
    for by_seed, events in ((False, 2), (True, 4)):
        run.insert_seed_by_seed = by_seed
        while run.counters["ga_events"].sum() < events:
            run.step()
    run.insert_seed_by_seed = None
    kernels = (run._advance, run._insert, run._gather, run._insert_at)
    sizes = tuple(k._cache_size() for k in kernels)
    assert sizes == (1, 1, 1, 1)
    for _ in range(300):
        run.step()
    assert run.counters["ga_events"].sum() > 8
    assert tuple(k._cache_size() for k in kernels) == sizes


def test_offspring_inserted_seed_by_seed_equal_one_insertion_for_all():
    cfg = _cfg("mlp", N=40, theta_ga=10.0)
    runs = []
    for by_seed in (True, False):
        run = _run(cfg, [0, 1, 2, 3], 6)
        run.insert_seed_by_seed = by_seed
        run.run(progress=False)
        runs.append(run)
    by_seed, together = runs
    assert by_seed._insert_at._cache_size() == 1  # it did go in seed by seed
    assert by_seed.counters["ga_events"].min() > 0
    for i in range(4):
        assert _curves(by_seed, i) == _curves(together, i)
    _assert_trees_equal(by_seed.state, together.state)
    pop = jax.device_get(by_seed.state.pop)
    np.testing.assert_array_equal(pop.whash, weights_hash(pop.net.weights))


@pytest.mark.parametrize("net", ["snn", "mlp"])
def test_population_invariants_hold_at_every_step(net):
    cfg = _cfg(net)
    run = _run(cfg, [5, 6], 30)
    legal = legal_links(net, 2, cfg.max_hidden)
    for _ in range(400):
        run.step()
        pop = jax.device_get(run.state.pop)
        alive = pop.alive
        assert np.all(pop.num.sum(axis=1) <= cfg.N)
        np.testing.assert_array_equal(alive, pop.num > 0)
        rates = pop.rates[alive]
        assert np.all((rates >= cfg.rate_min) & (rates <= 1.0))
        hidden = pop.net.node_alive.sum(-1)[alive]
        assert np.all((hidden >= 1) & (hidden <= cfg.max_hidden))
        live = np.asarray(live_links(legal, pop.net.node_alive, 2))
        assert not np.any(pop.net.enabled[alive] & ~live[alive])
        if net == "snn":
            assert np.all(pop.net.weights[alive] >= 0) and np.all(pop.net.weights[alive] <= 1)
        assert not np.any(run.state.prev_mask & ~run.state.pop.alive)
        # Covering and the GA keep every slot's cached hash (xcsf.identical reads it).
        np.testing.assert_array_equal(pop.whash, weights_hash(pop.net.weights))
    assert run.counters["ga_events"].sum() > 0
    # Probes start from (0.25, 0.25) jittered by up to 5%: n* is 28 or 29 (SPEC 5.2).
    opts = [o for c in run.curves for o in c["probe_opt"]]
    assert opts and set(opts) <= {28, 29}


def test_bad_arguments_raise_value_error():
    cfg = _cfg("mlp")
    with pytest.raises(ValueError, match="seeds"):
        _run(cfg, [], 4)
    with pytest.raises(ValueError, match="n_trials"):
        _run(cfg, [0], 0)
    with pytest.raises(ValueError, match="gridworld"):
        Run("no-such-env", cfg, seeds=[0], n_trials=4)
    with pytest.raises(ValueError, match="config"):
        Run("gridworld", {"N": 10}, seeds=[0], n_trials=4)
    too_many = jax.local_device_count() + 1
    with pytest.raises(ValueError, match="devices must be an integer"):
        Run("gridworld", cfg, seeds=list(range(too_many)), n_trials=4, devices=too_many)


def test_device_count_on_one_device():
    """The two-device cases run in the subprocess of the split test below."""
    if jax.local_device_count() == 1:
        assert device_count(1) == 1 and device_count(6) == 1 and device_count(6, 1) == 1
    else:
        assert device_count(1) == 1 and device_count(6, 1) == 1


_SPLIT_CHECK = """
import jax, numpy as np
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run, device_count
from envs import GridParams
assert jax.local_device_count() == 2
# The default is the most devices that divide the seed count; an explicit count must divide it.
assert (device_count(1), device_count(5), device_count(6), device_count(6, 1)) == (1, 1, 2, 1)
try:
    device_count(3, 2)
    raise SystemExit("device_count(3, 2) did not raise")
except ValueError as e:
    assert "divide" in str(e)
# TCS: its state carries the most (membranes, the set in control); the XCS step is wrapped alike.
# theta_ga as in test_seed_alone_equals_seed_in_batch's TCS case
cfg = XCSFConfig(net="snn", N=60, max_hidden=4, cover_batch=64, tcs=True, theta_ga=5.0)
# The third splits too and inserts GA offspring seed by seed, one seed per device per call.
runs = [Run("gridworld", cfg, seeds=[3, 7], n_trials=6, env_params=GridParams(max_steps=40),
            devices=d) for d in (1, 2, 2)]
runs[2].insert_seed_by_seed = True
for r in runs:
    r.run(progress=False)
assert "seed" in str(runs[1].state.pop.alive.sharding)
assert runs[2]._insert_at._cache_size() == 1
assert runs[0].counters["ga_events"].sum() > 0
for other in runs[1:]:
    for c1, c2 in zip(runs[0].curves, other.curves, strict=True):
        for k in c1:
            assert np.array_equal(c1[k], c2[k], equal_nan=True), k
    for k in runs[0].counters:
        assert np.array_equal(runs[0].counters[k], other.counters[k])
    a, b = (jax.tree.leaves(jax.device_get(r.state)) for r in (runs[0], other))
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
print("split ok")
"""


@pytest.mark.slow
def test_seeds_split_over_two_cpu_devices_give_the_one_device_results():
    """Run(devices=2) in a process with two CPU devices, also with seed-by-seed GA insertion:
    curves, counters and every state array equal the one-device run's, bit for bit (spiking
    TCS). Slow: about 70 s of compilation in its own process (three runs); CI runs it with the
    other slow tests."""
    env = {**os.environ, "JAX_NUM_CPU_DEVICES": "2"}
    root = Path(__file__).resolve().parents[2]
    out = subprocess.run(
        [sys.executable, "-c", _SPLIT_CHECK], env=env, cwd=root, capture_output=True, text=True
    )
    assert out.returncode == 0 and "split ok" in out.stdout, out.stderr[-3000:]


def _random_policy_mean_steps(n_starts: int = 2000) -> float:
    """Mean moves of a uniformly random policy on the real grid (cap 200), from the env alone."""
    return float(random_policy_steps("gridworld", 200, n_starts).mean())


@pytest.mark.parametrize("net", [pytest.param("snn", marks=pytest.mark.slow), "mlp"])
def test_learns_on_the_grid(net):
    # Threshold from measurement: a random policy needs about 185 moves (cap 200); this run
    # (N = 200, 100 explore + exploit trials, seed 0) measured 33.8 (SNN) and 57.7 (MLP) moves
    # over its last 20 exploit trials, from 200 over its first 10. Half the random policy's mean
    # (about 93) is well above both and far below random.
    random_mean = _random_policy_mean_steps()
    assert random_mean > 150
    run = Run("gridworld", XCSFConfig(net=net, N=200, max_hidden=6), seeds=[0], n_trials=100)
    res = run.run(progress=False)
    late = float(np.mean(res["seeds"][0]["curves"]["exploit_steps"][-20:]))
    assert late < 0.5 * random_mean, (late, random_mean)


@pytest.mark.slow
def test_tcs_learns_on_the_grid():
    # Threshold from measurement: SNN-TCS, N = 200, 100 explore + exploit trials measured 31.2,
    # 25.9 and 60.3 moves (2.15, 2.15, 4.45 [M] formations) over the last 20 exploit trials for
    # seeds 0, 1, 2, from 128-192 over the first 10; MLP-TCS seed 0 only reached 143 moves in
    # that budget (the paper's MLP-TCS is also the slower learner). Half a random policy's mean
    # (about 93 moves) is the bar, as for the non-TCS engine.
    random_mean = _random_policy_mean_steps()
    cfg = XCSFConfig(net="snn", N=200, max_hidden=6, tcs=True)
    res = Run("gridworld", cfg, seeds=[0], n_trials=100).run(progress=False)
    curves = res["seeds"][0]["curves"]
    late = float(np.mean(curves["exploit_steps"][-20:]))
    assert late < 0.5 * random_mean, (late, random_mean)
    formations = np.asarray(curves["exploit_formations"])
    assert np.all(formations >= 1) and np.all(formations <= curves["exploit_steps"])
    assert float(np.mean(formations[-20:])) < float(np.mean(formations[:10]))


@pytest.mark.parametrize("tcs_on", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_parents_picked_after_the_device_loop_equal_the_steps(tcs_on):
    # Run.advance picks the GA parents once, from the last step's draws; `k.step` picks them at
    # every step. Stepped one call per step until GA events, both give the same parents.
    cfg = _cfg("mlp", N=40, theta_ga=2.0, tcs=tcs_on)
    run = _run(cfg, [0, 1], 20)
    step_all = jax.jit(jax.vmap(run.kernels.step))
    seen = []
    run_ga = run._run_ga

    def record(events, parents):
        seen.append((events.copy(), parents.copy()))
        run_ga(events, parents)

    run._run_ga = record
    checked = 0
    for _ in range(400):
        _, want = jax.device_get(step_all(jax.tree.map(lambda a: a.copy(), run.state)))
        seen.clear()
        run.advance(max_steps=1)
        np.testing.assert_array_equal(bool(seen), want.ga.any())
        if seen:
            events, got = seen[0]
            np.testing.assert_array_equal(events, want.ga)
            np.testing.assert_array_equal(got[events], want.parents[events])
            checked += int(events.sum())
        if checked >= 6:
            break
    assert checked >= 6


def test_probe_rules_by_hand():
    """`probe_rules`: exact is the recorded curve; unjittered is at the goal within n* = 29."""
    from jaxlcs.runner import probe_rules

    curves = {
        "probe_steps": [28, 29, 29, 200, 30],
        "probe_opt": [28, 28, 29, 29, 29],
        "probe_goal": [True, True, True, False, True],
        "probe_optimal": [True, False, True, False, False],
        "probe_formations": [2, 2, 3, 10, 2],
    }
    got = probe_rules(curves, _cfg("snn"), 29)
    np.testing.assert_array_equal(got["exact"], [True, False, True, False, False])
    np.testing.assert_array_equal(got["unjittered"], [True, True, True, False, False])
    # Under TCS (timeout 20) the moves criterion also asks for ceil(opt / 20) = 2 formations.
    got = probe_rules(curves, _cfg("snn", tcs=True, timeout=20), 29)
    np.testing.assert_array_equal(got["unjittered"], [True, True, False, False, False])


def test_results_report_stability_under_both_probe_rules():
    """time_to_stability is the unjittered rule's; *_exact reads the recorded probe_optimal."""
    run = Run("gridworld", _cfg("mlp"), seeds=[0, 1], n_trials=400)
    # Seed 0: 60 probes of 29 moves from jittered starts needing 28 (unjittered-optimal only)
    # after 5 misses; seed 1: 60 exact probes (28 of 28) after 3 of 30 moves.
    for c, steps, opt in (
        (run.curves[0], [200] * 5 + [29] * 60, [29] * 5 + [28] * 60),
        (run.curves[1], [30] * 3 + [28] * 60, [29] * 3 + [28] * 60),
    ):
        c["probe_steps"], c["probe_opt"] = steps, opt
        c["probe_goal"] = goal = [s < 200 for s in steps]
        c["probe_optimal"] = [g and s == o for s, o, g in zip(steps, opt, goal, strict=True)]
    res = run.results()
    assert res["probe_rule"] == "unjittered" and res["unjittered_opt"] == 29
    s0, s1 = res["seeds"]
    assert (s0["time_to_stability"], s0["stabilised"]) == (2 * 5 + 1, True)
    assert (s0["time_to_stability_unjittered"], s0["stabilised_unjittered"]) == (11, True)
    assert (s0["time_to_stability_exact"], s0["stabilised_exact"]) == (-1, False)
    assert (s1["time_to_stability"], s1["time_to_stability_exact"]) == (7, 7)
    # The recorded curve is left as it was: the exact rule's.
    assert list(s0["curves"]["probe_optimal"]) == [False] * 65
