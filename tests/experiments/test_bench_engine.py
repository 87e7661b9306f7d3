"""The engine benchmark's pieces on tiny sizes (no timing assertions)."""

import json

import numpy as np
import pytest

from experiments.bench import engine

TINY = {
    "engine": [("mlp", 60, 2)],
    "xcsf_sizes": [60],
    "rollouts": [(64, 1)],
    "memory": {"N": 60, "seeds": [1, 2], "steps": 3},
    "rounds": 2,
    "block_s": 0.05,
    "warmup_steps": 2,
    "warmup_trials": 2,
}


def test_numpy_grid_world_follows_the_rules():
    env = engine.GridWorldNp(seed=0)
    for _ in range(20):
        obs = env.reset()
        assert env._pos().sum() <= env.goal + env.tol
        assert np.all((obs >= 0) & (obs <= 1))
    env.anchor, env.offset, env.steps = np.array([0.0, 0.98]), np.zeros(2, np.int64), 0
    obs, reward, goal, over = env.act(0)  # North into the wall: clipped to y = 1
    assert np.allclose(env._pos(), [0.0, 1.0]) and reward == 0.0 and not over
    assert np.all(np.abs(obs - env._pos()) <= 0.05 * env._pos() + 1e-12)
    env.anchor = np.array([0.9, 1.0])
    _, reward, goal, over = env.act(1)  # East: x + y = 1.95 > 1.9
    assert reward == 1000.0 and goal and over
    env.reset()
    steps = 0
    over = False
    while not over:
        _, _, goal, over = env.act(3 if steps % 2 else 1)  # back and forth, never the goal
        steps += 1
    assert steps == 200 or goal


def test_memory_fit_splits_fixed_and_per_seed():
    memory = [
        {"S": 1, "baseline_mb": 100.0, "peak_mb": 160.0},
        {"S": 4, "baseline_mb": 100.0, "peak_mb": 190.0},
    ]
    fit = engine.memory_fit(memory)
    assert fit["per_seed_mb"] == pytest.approx(10.0)
    assert fit["fixed_mb"] == pytest.approx(50.0)


@pytest.mark.slow
def test_tiny_profile_runs_and_writes_json(tmp_path, capsys):
    result = engine.bench(TINY, "test", with_xcsf=engine.xcsf_check(60) is None)
    engine.report(result)
    path = engine.save(result, tmp_path)
    saved = json.loads(path.read_text())
    (case,) = saved["engine"]
    assert case["S"] == 2 and case["env_steps_per_s"] > 0 and len(case["blocks"]) == 2
    assert 0 <= case["host_share"] <= 1
    assert [m["S"] for m in saved["memory"]] == [1, 2]
    assert all("error" not in m for m in saved["memory"]), saved["memory"]
    assert saved["rollout"][0]["N"] == 64
    assert {t["target"] for t in saved["targets"]} and saved["load_average_per_round"]
    assert "target" in capsys.readouterr().out


def test_bench_devices_rejects_bad_cases_before_starting_jax():
    from experiments.bench import devices

    with pytest.raises(ValueError, match="--devices"):
        devices._parse(["--devices", "1"])
    with pytest.raises(ValueError, match="net:N:S"):
        devices._parse(["--devices", "2", "--cases", "lif:2000:4"])
    with pytest.raises(ValueError, match="multiple of --devices"):
        devices._parse(["--devices", "2", "--cases", "snn:2000:3"])
    args = devices._parse(["--devices", "2", "--cases", "mlp:200:4"])
    assert args.cases == [("mlp", 200, 4)]
