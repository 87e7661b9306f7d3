"""experiments.bench.profile_step: a trace of Run.advance summed per XLA op."""

import json

import pytest

from experiments.bench import profile_step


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
