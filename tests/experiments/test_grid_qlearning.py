"""The Q-learning experiment script: a tiny run writes a well-formed summary and resumes."""

import json
import math

import numpy as np
import pytest

from experiments.grid_qlearning import REVERTS, main, stability_entry

ARGV = ["--grid", "0.05", "--seeds", "2", "--trials", "20", "--no-progress"]
DEFAULT = "step0.05-uniform-alpha0.1-first-frozen-unjittered-cap100000-probecap200"


def test_tiny_run_writes_summary_and_skips_on_rerun(tmp_path, capsys):
    argv = [*ARGV, "--out", str(tmp_path)]
    main(argv)
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["experiment"] == "grid_qlearning"
    assert summary["machine"]["cores"] >= 1
    entry = summary["configs"][DEFAULT]
    assert entry["n_trials"] == 20 and entry["seeds"] == [0, 1]
    assert entry["config"] == {
        "alpha": 0.1,
        "gamma": 0.99,
        "epsilon": 0.1,
        "policy": "uniform",
        "ties": "first",
        "exploit_learns": False,
        "optimal": "unjittered",
        "probe_max_steps": 200,
    }
    assert entry["env_params"]["step"] == 0.05 and entry["wall_time_s"] > 0
    assert entry["env_params"]["max_steps"] == 100000

    curves = np.load(tmp_path / f"{DEFAULT}_curves.npz")
    assert curves["exploit_steps"].shape == (2, 10) and curves["probe_optimal"].shape == (2, 10)
    assert (curves["probe_unjittered_steps"] == 29).all() and curves["probe_steps"].max() <= 200
    # 10 probes cannot hold a 50-probe streak: both seeds are reported, as unstabilised.
    none = {"mean": None, "std": None, "values": [None, None], "n": 0, "n_seeds": 2}
    for key in ("stability", "stability_unjittered", "stability_exact"):
        assert entry["metrics"][key] == none
        if key != "stability":
            assert entry["metrics"][key + "_explore"] == none
    assert entry["stabilised"] == [False, False]
    # Final exploit steps: per seed, the mean of the last 10% (1 of 10) exploit trials.
    final = entry["metrics"]["final_exploit_steps"]
    np.testing.assert_allclose(final["values"], curves["exploit_steps"][:, -1])
    assert math.isclose(final["mean"], float(curves["exploit_steps"][:, -1].mean()))
    assert all(1 <= v <= 100000 for v in final["values"])
    assert "0 of 2 seeds stabilised" in capsys.readouterr().out

    mtime = (tmp_path / f"{DEFAULT}_curves.npz").stat().st_mtime_ns
    main(argv)
    assert "skipping" in capsys.readouterr().out
    assert (tmp_path / f"{DEFAULT}_curves.npz").stat().st_mtime_ns == mtime
    assert json.loads((tmp_path / "summary.json").read_text())["configs"].keys() == {DEFAULT}


def test_reading_flags_name_and_set_the_configuration(tmp_path):
    argv = [*ARGV, "--trials", "4", "--out", str(tmp_path), "--max-moves", "300"]
    argv += ["--policy", "epsilon-greedy", "--ties", "random", "--exploit-learns"]
    argv += ["--optimal", "exact", "--alpha", "0.2", "--noise-model", "additive"]
    summary = main(argv)
    (name,) = summary["configs"]
    assert (
        name
        == "step0.05-epsilon-greedy0.1-alpha0.2-random-learns-exact-cap300-probecap200-additive"
    )
    entry = summary["configs"][name]
    assert entry["config"]["policy"] == "epsilon-greedy" and entry["config"]["ties"] == "random"
    assert entry["config"]["exploit_learns"] is True and entry["config"]["optimal"] == "exact"
    assert entry["env_params"]["max_steps"] == 300
    assert entry["env_params"]["noise_model"] == "additive"


def test_reverts_run_one_change_each(tmp_path):
    argv = [*ARGV, "--trials", "2", "--seeds", "1", "--max-moves", "300", "--reverts"]
    summary = main([*argv, "--out", str(tmp_path)])
    entries = list(summary["configs"].values())
    assert len(entries) == 1 + len(REVERTS)

    def fields(entry):
        return {**entry["config"], **entry["env_params"]}

    default = fields(entries[0])
    assert default["policy"] == "uniform" and default["max_steps"] == 300
    changed = []
    for entry in entries[1:]:
        diff = {k: v for k, v in fields(entry).items() if v != default[k]}
        assert len(diff) == 1, diff
        changed.append(diff)
    assert changed == [
        {"policy": "epsilon-greedy"},
        {"max_steps": 200},
        {"alpha": 0.2},
        {"ties": "random"},
        {"exploit_learns": True},
        {"optimal": "exact"},
        {"noise_model": "additive"},
    ]


def test_first_seed_must_not_be_negative(tmp_path):
    with pytest.raises(ValueError, match="--first-seed"):
        main(["--first-seed", "-1", "--out", str(tmp_path), "--no-progress"])


def test_max_moves_must_be_positive(tmp_path):
    with pytest.raises(ValueError, match="--max-moves"):
        main([*ARGV, "--max-moves", "0", "--out", str(tmp_path)])


def test_explore_count_from_an_entry_stored_without_it():
    """Entries stored before the explore count get it from the all count: t = 2k + 1 -> k."""
    stored = {"values": [193.0, None, 81.0, 59.0], "n": 3, "n_seeds": 4, "mean": 111.0}
    m = {"stability": stored, "stability_unjittered": stored}
    got = stability_entry(m, "unjittered", "explore")
    assert got["values"] == [96.0, None, 40.0, 29.0]  # (193 - 1) / 2, ..., by hand
    assert got["mean"] == pytest.approx(55.0) and got["n"] == 3
    assert stability_entry(m, "unjittered", "all") is stored
    # The exact rule's key is absent: it falls back to the config's own stability.
    assert stability_entry(m, "exact", "explore")["values"] == [96.0, None, 40.0, 29.0]
