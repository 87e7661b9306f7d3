"""experiments.analysis.compare_trials: per-trial windows of runs and floors, with Mann-Whitney
U p."""

import json
import pickle
from types import SimpleNamespace

import numpy as np
import pytest

from experiments import khepera
from experiments.analysis import compare_trials
from experiments.common import write_json, write_npz


def _folder(path, name, seeds, **curves):
    """A finished-looking results folder: `<name>_curves.npz` ([seeds, trials] arrays) and a
    summary naming the seeds."""
    path.mkdir(parents=True)
    write_npz(path / f"{name}_curves.npz", {k: np.asarray(v) for k, v in curves.items()})
    write_json(path / "summary.json", {"configs": {name: {"seeds": seeds}}})
    return path


def test_windows_of_two_runs_give_each_side_and_the_exact_p(tmp_path, capsys):
    # Fully separated samples of 3 against 3: the exact two-sided p is 2 / C(6, 3) = 0.1.
    a = _folder(tmp_path / "a", "snn", [4], exploit_formations=[[1, 2, 3, 9, 9, 8, 30]])
    b = _folder(tmp_path / "b", "snn", [7], exploit_formations=[[4, 5, 6, 9, 9, 8, 1]])
    got = compare_trials.main([str(a), str(b), "--windows", "0:3,3:6,5:end", "--within", "3",
                               "--json", str(tmp_path / "out.json")])  # fmt: skip
    rows = got["rows"]
    assert [r["window"] for r in rows] == [[0, 3], [3, 6], [5, 7]]
    assert rows[0]["p"] == [pytest.approx(0.1)]
    assert rows[1]["p"] == [pytest.approx(1.0)]  # the same trials
    first, second = rows[0]["runs"]
    assert first == {"n": 3, "mean": 2.0, "median": 2.0, "within": 1.0}
    assert second == {"n": 3, "mean": 5.0, "median": 5.0, "within": 0.0, "seed": 7}
    assert rows[2]["runs"][0]["mean"] == 19.0 and rows[0]["seed"] == 4
    text = capsys.readouterr().out
    assert "n 3, 2 (2), 100% <= 3" in text and "0.1" in text
    assert json.loads((tmp_path / "out.json").read_text())["rows"][0]["p"] == [pytest.approx(0.1)]
    # Another column, and a window past the end cut to what the run has.
    got = compare_trials.main([str(a), str(b), "--column", "exploit_formations", "--windows",
                               "6:50"])  # fmt: skip
    assert got["rows"][0]["window"] == [6, 7] and got["rows"][0]["runs"][0]["n"] == 1
    # A run still going (shorter) gives what it has; a window past every run is left out.
    short = _folder(tmp_path / "s", "snn", [4], exploit_formations=[[1, 2, 3, 4]])
    got = compare_trials.main([str(short), str(b), "--windows", "2:6,9:12"])
    (row,) = got["rows"]
    assert row["window"] == [2, 6] and [r["n"] for r in row["runs"]] == [2, 4]
    got = compare_trials.main([str(short), str(b), "--windows", "5:7"])
    assert got["rows"][0]["runs"][0] == {"n": 0} and got["rows"][0]["p"] == [None]


def test_refusals_name_what_is_wrong(tmp_path):
    a = _folder(tmp_path / "a", "snn", [0], exploit_formations=[[1, 2]])
    two = _folder(tmp_path / "two", "snn", [0, 1], exploit_formations=[[1, 2], [3, 4]])
    for text, match in [("3:2", "needs 0 <= lo < hi"), ("x:2", "is not lo:hi"), ("4", "lo:hi")]:
        with pytest.raises(ValueError, match=match):
            compare_trials.main([str(a), str(a), "--windows", text])
    with pytest.raises(ValueError, match="no per-trial column 'steps'; it has"):
        compare_trials.main([str(a), str(a), "--column", "steps"])
    with pytest.raises(ValueError, match="give a second run or --floor"):
        compare_trials.main([str(a)])
    with pytest.raises(ValueError, match="has 1 seeds"):
        compare_trials.main([str(two), str(a)])
    with pytest.raises(ValueError, match="--floor-trials must be >= 1"):
        compare_trials.main([str(a), "--floor", "forward", "--floor-trials", "0"])
    with pytest.raises(ValueError, match="checkpoint beside"):
        compare_trials.main([str(a), "--floor", "forward"])


def _checkpoint(path, env="khepera", tcs=True):
    blob = {
        "env": env,
        "env_params": "the run's params",
        "config": SimpleNamespace(tcs=tcs, timeout=17),
        "seeds": [3],
        "curves": [{"exploit_formations": np.array([10.0, 11, 12, 40, 50])}],
    }
    path.write_bytes(pickle.dumps(blob))
    return path


def test_floors_run_on_the_runs_params_and_timeout(tmp_path, monkeypatch):
    """A floor is a `reference_report` on the params and TCS timeout in the first run's
    checkpoint; all its trials are compared with each window."""
    calls = []

    def fake_report(params, n_trials, timeout, policy):
        calls.append((params, n_trials, timeout, policy))
        return {"formations": [20 + k for k in range(n_trials)], "periods": [1] * n_trials}

    monkeypatch.setattr(khepera, "reference_report", fake_report)
    ckpt = _checkpoint(tmp_path / "snn.ckpt")
    got = compare_trials.main([str(ckpt), "--floor", "forward,reactive", "--floor-trials", "3",
                               "--windows", "0:3,3:end"])  # fmt: skip
    assert calls == [
        ("the run's params", 3, 17, "forward"),
        ("the run's params", 3, 17, "reactive"),
    ]
    first, second = got["rows"]
    # [10, 11, 12] all below [20, 21, 22]: the exact p is 0.1; [40, 50] all above: 2 / C(5, 2).
    assert first["floor_p"] == {"forward": pytest.approx(0.1), "reactive": pytest.approx(0.1)}
    assert second["floor_p"]["forward"] == pytest.approx(0.2)
    assert first["floors"]["forward"] == {"n": 3, "mean": 21.0, "median": 21.0}
    assert got["floors"]["reactive"] == [20.0, 21.0, 22.0]
    # A folder finds its checkpoint beside the curves; other worlds and columns are refused.
    folder = _folder(tmp_path / "f", "snn", [3], exploit_formations=[[10, 11, 12]])
    _checkpoint(folder / "snn.final.ckpt")
    got = compare_trials.main([str(folder), "--floor", "forward", "--floor-trials", "3"])
    assert got["rows"][0]["floor_p"]["forward"] == pytest.approx(0.1)
    with pytest.raises(ValueError, match="is not one of"):
        compare_trials.main([str(ckpt), "--floor", "sideways"])
    with pytest.raises(ValueError, match="not 'probe_steps'"):
        compare_trials.main([str(ckpt), "--floor", "forward", "--column", "probe_steps"])
    grid = _checkpoint(tmp_path / "grid.ckpt", env="gridworld")
    with pytest.raises(ValueError, match="ran on 'gridworld'"):
        compare_trials.main([str(grid), "--floor", "forward"])
    plain = _checkpoint(tmp_path / "plain.ckpt", tcs=False)
    with pytest.raises(ValueError, match="plain.ckpt ran without TCS"):
        compare_trials.main([str(plain), "--floor", "forward"])
