"""experiments.reproduce on a tiny experiment list: a real (tiny) Q-learning run, a script that
does not exist yet and one that fails; the report, its figures, and resuming on a rerun."""

import sys
import types

import pytest

from experiments import reproduce

TINY_Q = reproduce.Experiment(
    "grid_qlearning",
    "Q-learning",
    quick_args=("--grid", "0.05", "--trials", "20", "--seeds", "2"),
    figures="steps",
    pvalues=False,
)
MISSING = reproduce.Experiment("not_written_yet", "Missing")
BROKEN = reproduce.Experiment("broken_for_test", "Broken")


@pytest.fixture
def tiny_list(monkeypatch):
    def broken_main(argv):
        raise RuntimeError("boom")

    monkeypatch.setitem(
        sys.modules, "experiments.broken_for_test", types.SimpleNamespace(main=broken_main)
    )
    monkeypatch.setattr(reproduce, "EXPERIMENTS", (TINY_Q, MISSING, BROKEN))


def test_report_tables_figures_skips_and_failures(tmp_path, tiny_list, capsys):
    out = tmp_path / "rep"
    outcomes = reproduce.main(["--quick", "--out", str(out), "--no-progress"])
    assert [o.status for o in outcomes] == ["ran", "skipped", "failed"]
    printed = capsys.readouterr().out
    assert "not_written_yet: skipped: experiments.not_written_yet is not importable yet" in printed
    assert "broken_for_test: failed: RuntimeError: boom" in printed
    report = (out / "REPORT.md").read_text()
    for part in ("## Machine", "## Commands", "| cpu |", "Wall time of this invocation"):
        assert part in report
    args = f"--quick --grid 0.05 --trials 20 --seeds 2 --out {out}/grid_qlearning --no-progress"
    assert f"`python -m experiments.grid_qlearning {args}`" in report
    assert "| stability |" in report and "82.6" in report  # ours beside the paper's
    # The default configuration's name (experiments.grid_qlearning.config_name).
    name = "grid_qlearning-step0.05-uniform-alpha0.1-first-frozen-unjittered-cap100000-probecap200"
    png = out / "figures" / f"{name}.png"
    assert png.stat().st_size > 0
    assert f"](figures/{name}.png)" in report
    assert "**skipped**" in report and "**failed**: RuntimeError: boom" in report

    reproduce.main(["--quick", "--out", str(out), "--no-progress", "--only", "grid_qlearning"])
    assert "stored earlier, skipping" in capsys.readouterr().out


def test_only_rejects_unknown_names(tmp_path, tiny_list):
    with pytest.raises(SystemExit):
        reproduce.main(["--out", str(tmp_path), "--only", "nope"])


def test_default_list_names_every_experiment_family():
    names = [e.name for e in reproduce.EXPERIMENTS]
    assert names == [
        "grid_qlearning",
        "grid_nxcsf",
        "grid_tcs",
        "grid_tcs_small_step",
        "mountain_car",
        "khepera",
    ]
    argv = reproduce.EXPERIMENTS[0].argv("paper", reproduce.Path("r"), progress=False)
    assert argv == ["--paper", "--sweep-alpha", "--out", "r", "--no-progress"]
