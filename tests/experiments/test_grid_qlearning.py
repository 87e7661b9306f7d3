"""The Q-learning experiment script: a tiny run writes a well-formed summary and resumes."""

import json
import math

import numpy as np
import pytest

from experiments.grid_qlearning import main

ARGV = ["--grid", "0.05", "--seeds", "2", "--trials", "20", "--no-progress"]


def test_tiny_run_writes_summary_and_skips_on_rerun(tmp_path, capsys):
    argv = [*ARGV, "--out", str(tmp_path)]
    main(argv)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["experiment"] == "grid_qlearning"
    assert summary["machine"]["cores"] >= 1
    entry = summary["configs"]["step0.05-alpha0.2-eps0.1"]
    assert entry["n_trials"] == 20 and entry["seeds"] == [0, 1]
    assert entry["config"]["alpha"] == 0.2 and entry["config"]["gamma"] == 0.99
    assert entry["env_params"]["step"] == 0.05 and entry["wall_time_s"] > 0

    curves = np.load(tmp_path / "step0.05-alpha0.2-eps0.1_curves.npz")
    assert curves["exploit_steps"].shape == (2, 10) and curves["probe_optimal"].shape == (2, 10)
    # 10 probes cannot hold a 50-probe streak: both seeds are reported, as unstabilised.
    stab = entry["metrics"]["stability"]
    assert stab == {"mean": None, "std": None, "values": [None, None], "n": 0, "n_seeds": 2}
    assert entry["stabilised"] == [False, False]
    # Final exploit steps: per seed, the mean of the last 10% (1 of 10) exploit trials.
    final = entry["metrics"]["final_exploit_steps"]
    np.testing.assert_allclose(final["values"], curves["exploit_steps"][:, -1])
    assert math.isclose(final["mean"], float(curves["exploit_steps"][:, -1].mean()))
    assert all(1 <= v <= 200 for v in final["values"])
    assert "0 of 2 seeds stabilised" in capsys.readouterr().out

    mtime = (tmp_path / "step0.05-alpha0.2-eps0.1_curves.npz").stat().st_mtime_ns
    main(argv)
    assert "skipping" in capsys.readouterr().out
    assert (tmp_path / "step0.05-alpha0.2-eps0.1_curves.npz").stat().st_mtime_ns == mtime
    assert json.loads((tmp_path / "summary.json").read_text())["configs"].keys() == {
        "step0.05-alpha0.2-eps0.1"
    }


def test_first_seed_must_not_be_negative(tmp_path):
    with pytest.raises(ValueError, match="--first-seed"):
        main(["--first-seed", "-1", "--out", str(tmp_path), "--no-progress"])
