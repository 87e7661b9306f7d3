"""experiments.bench.profile_step: a trace of Run.advance summed per XLA op."""

import json

import pytest

from experiments.bench import profile_step
from jaxlcs import Run, XCSFConfig


@pytest.mark.slow
def test_profile_step_writes_the_ops_of_a_traced_run(tmp_path, capsys):
    out = profile_step.main(
        ["--net", "mlp", "--N", "60", "--seconds", "0.5", "--warmup", "20", "--out", str(tmp_path)]
    )
    saved = json.loads((tmp_path / "mlp-N60-S1.json").read_text())
    assert saved["steps"] == out["steps"] > 0
    ops = saved["ops"]
    assert ops and ops[0]["us_per_step"] > 0  # (an op's events may last 0 ns)
    assert all(r["us_per_call"] >= 0 and r["calls_per_step"] > 0 for r in ops)
    # ranked by time per step, the largest first
    assert [r["us_per_step"] for r in ops] == sorted((r["us_per_step"] for r in ops), reverse=True)
    assert "us/step" in capsys.readouterr().out


def test_profile_step_refuses_bad_sizes():
    with pytest.raises(SystemExit):
        profile_step.main(["--N", "5"])


@pytest.mark.slow
def test_profile_step_continues_a_saved_run(tmp_path):
    run = Run("gridworld", XCSFConfig(net="mlp", N=60, max_hidden=4), seeds=[0], n_trials=1000)
    for _ in range(30):
        run.advance()
    path = tmp_path / "mlp.ckpt"
    run.save(path)
    trials = run.trials_done.copy()
    argv = ["--checkpoint", str(path), "--seconds", "0.5", "--warmup", "20", "--out", str(tmp_path)]
    out = profile_step.main(argv)
    saved = json.loads((tmp_path / "mlp.json").read_text())
    assert saved["checkpoint"] == str(path) and (saved["net"], saved["N"]) == ("mlp", 60)
    assert saved["steps"] == out["steps"] > 0 and saved["device_calls"] >= 1
    assert set(saved["host_s"]) == {"ga", "record"}
    assert 0 <= sum(saved["host_s"].values()) <= saved["wall_s"]
    assert (Run.load(path).trials_done == trials).all()  # the saved file is left as it was


def test_profile_step_names_a_corrupt_checkpoint(tmp_path):
    bad = tmp_path / "bad.ckpt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.ckpt"):
        profile_step.main(["--checkpoint", str(bad), "--out", str(tmp_path)])
