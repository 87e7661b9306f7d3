"""experiments.bench.speed: its table and the docs section it rewrites (no timing here)."""

from __future__ import annotations

import importlib.util

import pytest

from experiments.bench import speed


def _result() -> dict:
    return {
        "date": "2026-12-23T00:00:00+00:00",
        "command": "python -m experiments.bench.speed --quick",
        "machine": {"cpu": "Test CPU", "cores": 2},
        "load_average": (1.0, 1.0, 1.0),
        "baseline": "467ca6c",
        "results": {
            "snn N=20000 S=1": {
                "head_steps_per_s": 600.0,
                "baseline_steps_per_s": 150.0,
                "speedup": 4.0,
                "compile_s": 20.0,
                "recompiles": 0,
            },
            "snn N=2000 S=16": {
                "head_steps_per_s": 8000.0,
                "baseline_steps_per_s": 2000.0,
                "speedup": 4.0,
                "compile_s": 25.0,
                "recompiles": 0,
                "vs_xcsf": 2.5,
            },
            "xcsf N=2000 S=1": {"head_steps_per_s": 3200.0},
        },
    }


def test_table_lists_every_case_with_its_ratio():
    text = speed.table(_result())
    assert "snn N=20000 S=1  600" in text and "4.00x" in text
    assert "4.00x (2.5x xcsf)" in text and "xcsf N=2000 S=1  3200" in text


def test_write_doc_replaces_only_its_section(tmp_path, monkeypatch):
    doc = tmp_path / "benchmarks.md"
    doc.write_text(f"# Benchmarks\n\n{speed.BEGIN}\nold table\n{speed.END}\n\n## Older\nkept\n")
    monkeypatch.setattr(speed, "DOC", doc)
    speed.write_doc(_result())
    text = doc.read_text()
    assert "old table" not in text and "Test CPU" in text and "## Older\nkept" in text
    assert text.count(speed.BEGIN) == 1 and "600" in text


@pytest.mark.parametrize("flag", ["--seconds", "--blocks", "--rounds"])
def test_non_positive_settings_are_refused(flag):
    with pytest.raises(ValueError, match=flag):
        speed.main([flag, "0"])


def test_engine_module_follows_each_checkout_layout(tmp_path):
    assert importlib.util.find_spec(speed.engine_module(speed.ROOT)) is not None
    old = tmp_path / "old"
    (old / "experiments").mkdir(parents=True)
    (old / "experiments" / "bench_engine.py").write_text("")  # the layout of 467ca6c
    assert speed.engine_module(old) == "experiments.bench_engine"
    (old / "experiments" / "bench").mkdir()
    (old / "experiments" / "bench" / "engine.py").write_text("")  # issue 40's layout
    assert speed.engine_module(old) == "experiments.bench.engine"
    with pytest.raises(FileNotFoundError, match="bench_engine"):
        speed.engine_module(tmp_path)


TINY_CASE = {
    "config": {"net": "mlp", "N": 60, "max_hidden": 4},
    "seeds": 1,
    "warmup": 2,
    "blocks": 1,
    "seconds": 0.05,
}


@pytest.mark.slow
def test_child_runs_this_engine_and_the_baseline_where_its_worktree_is():
    roots = [speed.ROOT]
    base = speed.OUT_DIR / "baseline-467ca6c"  # made by a full run; absent from a fresh clone
    if (base / "jaxlcs").is_dir():
        roots.append(base)
    for root in roots:
        case = {**TINY_CASE, "engine_module": speed.engine_module(root)}
        result = speed.child(root, speed.CHILD, case, timeout=300)
        assert result["rates"][0] > 0 and result["steps"] >= 2, root
