"""The public API: `jaxlcs.train` over env objects, `Results` and its file format, safe loading."""

from __future__ import annotations

import dataclasses
import json
import os
import pickle

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

import jaxlcs
from envs import GridParams
from envs.base import Environment, action_decoding
from jaxlcs import results as results_mod
from jaxlcs.runner import Run, read_checkpoint

SMALL = jaxlcs.XCSFConfig(net="mlp", N=60, max_hidden=4, cover_batch=64)
SHORT = GridParams(max_steps=40)


def _train(seeds, **kw):
    kw.setdefault("trials", 8)
    return jaxlcs.train("gridworld", SHORT, SMALL, seeds=seeds, progress=False, **kw)


def test_train_gives_the_runs_curves_as_seed_by_trial_arrays():
    res = _train([3, 7])
    run = Run("gridworld", SMALL, [3, 7], 8, env_params=SHORT)
    run.run(progress=False)
    direct = run.results()["seeds"]
    assert res.seeds.tolist() == [3, 7]
    assert res.curves["exploit_steps"].shape == (2, 4)  # 8 explore + exploit trials: 4 exploit
    for name in direct[0]["curves"]:
        np.testing.assert_array_equal(
            res.curves[name], np.stack([d["curves"][name] for d in direct])
        )
    assert res.scalars["ga_events"].tolist() == [d["ga_events"] for d in direct]
    assert res.final["macroclassifiers"].tolist() == [
        d["final"]["macroclassifiers"] for d in direct
    ]
    assert res.config == SMALL
    # the final populations, one row block per seed
    np.testing.assert_array_equal(
        res.population["pred_w"], np.asarray(jax.device_get(run.state.pop.pred_w))
    )


def test_seeds_trained_apart_concatenate_to_the_seeds_trained_together():
    both = _train([0, 1])
    parts = jaxlcs.Results.concat([_train([0]), _train([1])])
    assert parts.seeds.tolist() == [0, 1]
    for name, a in both.curves.items():
        np.testing.assert_array_equal(parts.curves[name], a, err_msg=name)
    for name, a in both.scalars.items():
        np.testing.assert_array_equal(parts.scalars[name], a, err_msg=name)
    with pytest.raises(ValueError, match="seeds repeat"):
        jaxlcs.Results.concat([both, both])


def test_results_round_trip_through_a_file_without_pickles(tmp_path):
    res = _train([5])
    path = res.save(tmp_path / "r.npz")
    with np.load(path, allow_pickle=False) as z:  # numpy alone reads it
        meta = json.loads(z["meta.json"].tobytes())
        assert meta["format"] == "jaxlcs.results" and meta["n_trials"] == 8
        assert z["curve/exploit_steps"].shape == (1, 4)
    back = jaxlcs.Results.load(path)
    assert back.meta["commit"] == res.meta["commit"]
    for name in res.curves:
        np.testing.assert_array_equal(back.curves[name], res.curves[name])
    for name in res.population:
        np.testing.assert_array_equal(back.population[name], res.population[name])
    slim = jaxlcs.Results.load(res.save(tmp_path / "slim.npz", population=False))
    assert slim.population is None and slim.curves.keys() == res.curves.keys()


def test_to_dict_gives_back_the_runs_own_results_layout():
    """`Results.to_dict` is `Run.results()`'s dict: per seed its curves, final statistics and
    scalars, so code written for a run's results reads a saved Results too."""
    run = Run("gridworld", SMALL, [3, 7], 8, env_params=SHORT)
    direct = run.run(progress=False)
    back = jaxlcs.Results.from_run(run, population=False).to_dict()
    assert [s["seed"] for s in back["seeds"]] == [3, 7]
    for ours, theirs in zip(back["seeds"], direct["seeds"], strict=True):
        assert ours.keys() == theirs.keys() and ours["final"] == theirs["final"]
        for name, curve in theirs["curves"].items():
            np.testing.assert_array_equal(ours["curves"][name], curve, err_msg=name)
        scalars = {k: v for k, v in theirs.items() if k not in ("curves", "final")}
        assert {k: ours[k] for k in scalars} == scalars
    for key in ("config", "env_params", "n_trials", "probes", "unjittered_opt"):
        assert back[key] == json.loads(json.dumps(direct[key])), key  # tuples as JSON lists


def test_a_corrupt_or_foreign_results_file_raises_value_error(tmp_path):
    res = _train([5])
    good = res.save(tmp_path / "good.npz")
    cut = tmp_path / "cut.npz"
    cut.write_bytes(good.read_bytes()[:200])
    with pytest.raises(ValueError, match="cut.npz.*corrupt"):
        jaxlcs.Results.load(cut)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.arange(3))
    with pytest.raises(ValueError, match="foreign.npz has no meta.json"):
        jaxlcs.Results.load(foreign)
    newer = tmp_path / "newer.npz"
    meta = {**res.meta, "format": "jaxlcs.results", "version": results_mod.VERSION + 1}
    np.savez(newer, **{"meta.json": np.frombuffer(json.dumps(meta).encode(), np.uint8)})
    with pytest.raises(ValueError, match="version 2; this jaxlcs reads version 1"):
        jaxlcs.Results.load(newer)
    with pytest.raises(ValueError, match="does not exist"):
        jaxlcs.Results.load(tmp_path / "none.npz")


# ---------------------------------------------------------------- env objects


@struct.dataclass
class LineParams:
    length: int = struct.field(pytree_node=False, default=6)
    max_steps: int = struct.field(pytree_node=False, default=30)

    def validate(self) -> None:
        if self.length < 2:
            raise ValueError(f"length must be >= 2, got {self.length}")


@struct.dataclass
class LineState:
    x: jax.Array
    steps: jax.Array


def _line_env(instant: bool):
    """A corridor of `length` cells, actions left/right, the goal at the right end; with
    `instant`, every move reaches the goal. Defined anew per call, as a notebook cell redefines a
    class."""

    class Line(Environment[LineState, LineParams]):
        num_actions = 2
        obs_size = 1

        def reset_env(self, key, params):
            x = jax.random.randint(key, (), 0, params.length - 1)
            return jnp.array([x / params.length]), LineState(x, jnp.zeros((), jnp.int32))

        def step_env(self, key, state, action, params):
            x = jnp.clip(state.x + jnp.where(action == 1, 1, -1), 0, params.length - 1)
            steps = state.steps + 1
            goal = (x == params.length - 1) | instant
            capped = steps >= params.max_steps
            info = {"steps": steps, "truncated": capped & ~goal}
            reward = jnp.where(goal, 1000.0, 0.0)
            return jnp.array([x / params.length]), LineState(x, steps), reward, goal | capped, info

    return Line(LineParams())


def test_train_takes_an_env_object_and_a_redefined_env_compiles_afresh(monkeypatch):
    import envs

    cfg = dataclasses.replace(SMALL, N=40)
    walk = jaxlcs.train(_line_env(False), config=cfg, seeds=2, trials=10, progress=False)
    jump = jaxlcs.train(_line_env(True), config=cfg, seeds=2, trials=10, progress=False)
    assert walk.curves["explore_steps"].max() > 1
    assert np.all(jump.curves["explore_steps"] == 1) and np.all(jump.curves["explore_goal"])
    assert "probe_steps" not in walk.curves or walk.curves["probe_steps"].size == 0
    assert walk.meta["env"] == "Line"
    # the same for a name whose registry entry is replaced
    monkeypatch.setitem(envs.REGISTRY, "line", lambda: _line_env(False))
    walk = jaxlcs.train("line", config=cfg, seeds=2, trials=10, progress=False)
    monkeypatch.setitem(envs.REGISTRY, "line", lambda: _line_env(True))
    jump = jaxlcs.train("line", config=cfg, seeds=2, trials=10, progress=False)
    assert walk.curves["explore_steps"].max() > 1
    assert np.all(jump.curves["explore_steps"] == 1)


def test_action_decoding_comes_from_the_env_or_its_number_of_actions():
    assert action_decoding(_line_env(False)) == (0, 1, 0, 1)
    import envs

    assert action_decoding(envs.shared("mountain-car")) == (2, 1, 1, 0)
    bad = _line_env(False)
    bad.action_decoding = (0, 1, 2, 0)
    with pytest.raises(ValueError, match=r"action_decoding must be 4 actions in \[0, 2\)"):
        action_decoding(bad)


def test_train_refuses_what_is_not_an_env():
    with pytest.raises(ValueError, match="env must be a registered name"):
        jaxlcs.train(object(), config=SMALL, progress=False)
    with pytest.raises(ValueError, match="unknown environment 'gridwrold'"):
        jaxlcs.train("gridwrold", config=SMALL, progress=False)


def test_a_gymnax_environment_runs_as_it_is():
    gymnax = pytest.importorskip("gymnax")
    env, params = gymnax.make("MountainCar-v0")
    cfg = dataclasses.replace(SMALL, N=40)
    res = jaxlcs.train(env, params, cfg, seeds=2, trials=4, progress=False)
    steps = res.curves["exploit_steps"]
    assert steps.shape == (2, 2) and np.all((steps >= 1) & (steps <= 200))
    assert res.meta["env"] == "MountainCar"
    # the wrapper: observations rescaled to [0, 1], the trial capped at gymnax's 200 moves
    from envs.gymnax_env import wrap

    w = wrap(env)
    obs, state = w.reset(jax.random.PRNGKey(0), w.default_params)
    assert obs.shape == (2,) and np.all((obs >= 0) & (obs <= 1))
    for i in range(200):
        obs, state, _, done, info = w.step(jax.random.PRNGKey(i), state, 1, w.default_params)
        assert bool(done) == (i == 199) and bool(info["truncated"]) == (i == 199)


# ---------------------------------------------------------------- checkpoints


def test_a_corrupt_or_hostile_checkpoint_raises_value_error(tmp_path):
    run = Run("gridworld", SMALL, [0], 4, env_params=SHORT)
    path = tmp_path / "run.ckpt"
    run.save(path)
    assert read_checkpoint(path)["seeds"] == [0]
    cut = tmp_path / "cut.ckpt"
    cut.write_bytes(path.read_bytes()[:1000])
    with pytest.raises(ValueError, match="cut.ckpt: it is corrupt"):
        Run.load(cut)

    class Hostile:
        def __reduce__(self):
            return (os.system, ("echo pwned",))

    hostile = tmp_path / "hostile.ckpt"
    hostile.write_bytes(pickle.dumps({"curves": [], "seeds": [0], "config": Hostile()}))
    with pytest.raises(ValueError, match="refusing to load"):
        Run.load(hostile)
