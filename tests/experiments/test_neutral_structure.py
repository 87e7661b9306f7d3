"""The no-selection structure baseline (experiments/analysis/neutral_structure.py);
XCSFConfig.from_dict."""

import dataclasses
import json

import pytest

from experiments.analysis import neutral_structure
from jaxlcs.config import XCSFConfig


def test_config_round_trips_through_json_and_rejects_unknown_fields():
    cfg = XCSFConfig(net="snn", N=300, rate_init_max=(0.02, 0.02, 1.0, 0.02), tcs=True)
    back = XCSFConfig.from_dict(json.loads(json.dumps(dataclasses.asdict(cfg))))
    assert back == cfg
    assert XCSFConfig.from_dict({"N": 7}) == XCSFConfig(N=7)  # missing fields take defaults
    with pytest.raises(ValueError, match="unknown XCSFConfig field.*bogus"):
        XCSFConfig.from_dict({"bogus": 1})


def test_lineages_start_at_covering_and_drift_to_half_the_links():
    cfg = XCSFConfig(net="snn", max_hidden=6)
    stats = neutral_structure.neutral_lineages(cfg, 2, [0, 20], n_lineages=60, seed=1)
    born = stats[0]
    # Covering's networks (SPEC 2.8): one hidden neuron, every legal link enabled.
    assert born["hidden"] == 1 and born["connected"] == 1 and born["connectivity"] == 100
    late = stats[20]
    # Per-link flips at rate tau are symmetric, so without selection about half the links stay on.
    assert 40 < late["connectivity"] < 62
    assert 1 <= late["hidden"] <= 6 and late["connected"] <= late["hidden"]
    for rate in neutral_structure.RATES:
        assert cfg.rate_min <= late[rate] <= 1
    with pytest.raises(ValueError, match="generations"):
        neutral_structure.neutral_lineages(cfg, 2, [-1])
    with pytest.raises(ValueError, match="n_lineages"):
        neutral_structure.neutral_lineages(cfg, 2, [1], n_lineages=0)


def test_summary_comparison_uses_the_runs_generation_depth(tmp_path, capsys):
    cfg = XCSFConfig(net="mlp", N=50, max_hidden=4)
    metrics = {"neurons": {"mean": 2.5}, "connectivity": {"mean": 70.0}, "mutation": {"mean": 0.3}}
    entry = {
        "env": "gridworld",
        "config": dataclasses.asdict(cfg),
        "counters": {"ga_events": [25, 75]},  # 1 and 3 offspring per slot: 2 generations
        "metrics": metrics,
    }
    path = tmp_path / "summary.json"
    path.write_text(json.dumps({"configs": {"mlp": entry}}))
    result = neutral_structure.main([str(path), "--lineages", "40", "--deep", "3"])[str(path)]
    result = result["mlp"]
    assert result["generations_per_seed"] == [1.0, 3.0] and result["generations"] == 2
    assert result["deep_generations"] == 6 and "neutral_deep" in result["rows"]["mutation"]
    assert result["rows"]["neurons"]["run"] == 2.5 and result["rows"]["psi"]["run"] is None
    assert result["rows"]["connectivity"]["covering"] == 100
    assert (tmp_path / "neutral_structure.json").is_file()
    assert "2 generations" in capsys.readouterr().out
    with pytest.raises(ValueError, match="does not exist"):
        neutral_structure.main([str(tmp_path / "missing.json")])
    with pytest.raises(ValueError, match="--deep"):
        neutral_structure.main([str(path), "--deep", "0"])


def test_old_summary_without_env_needs_the_env_option(tmp_path):
    entry = {"config": {"N": 10}, "counters": {"ga_events": [0]}, "metrics": {}}
    with pytest.raises(ValueError, match="--env"):
        neutral_structure.compare(entry, n_lineages=1)


def test_flags_only_writes_the_drift_table(tmp_path, capsys):
    out = tmp_path / "drift.json"
    argv = ["--net", "mlp", "--max-hidden", "3", "--generations", "0", "1", "--lineages", "8"]
    stats = neutral_structure.main([*argv, "--out", str(out)])
    saved = json.loads(out.read_text())
    assert saved["settings"]["net"] == "mlp" and saved["settings"]["lineages"] == 8
    assert set(saved["stats"]) == {"0", "1"} and stats[0]["connectivity"] == 100
    assert "no selection" in capsys.readouterr().out
