"""The probe diagnostics: causes on hand-built probes, and replays on a tiny TCS grid run checked
against stepping the same probe one step at a time (`Run.play_steps`)."""

import json
import types

import numpy as np
import pytest

from envs.gridworld import GridParams
from experiments.analysis import probe_policy
from jaxlcs import xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run

STEP = 0.05


def _probe(moves, goal=True, opt=None, formations=2):
    """Rows as `Run.play` gives them for `_probe_record`, from a list of (dx, dy) moves."""
    pos = [np.array([0.25, 0.25])]
    for d in moves:
        pos.append(pos[-1] + np.asarray(d, float))
    pos = np.array(pos)
    after = pos[1:].copy()
    after[-1] = [0.25, 0.25]  # the next trial's start, as after a trial's last step
    t = len(moves)
    return {
        "before": pos[:-1],
        "after": after,
        "formations": np.full(t, formations),
        "goal": np.array([False] * (t - 1) + [goal]),
        "opt": np.full(t, 28 if opt is None else opt),
    }


FAKE_RUN = types.SimpleNamespace(
    env_params=GridParams(), config=XCSFConfig(net="mlp", tcs=True, timeout=20)
)
E_, N_, W_ = (STEP, 0.0), (0.0, STEP), (-STEP, 0.0)


@pytest.mark.parametrize(
    "moves, kw, cause, clipped, away",
    [
        ([E_] * 14 + [N_] * 14, {}, None, 0, 0),
        ([E_] * 14 + [(0.04, 0.0)] + [N_] * 14, {}, "wall", 1, 0),
        ([E_] * 14 + [(0.0, 0.0)] + [N_] * 14, {}, "wall", 1, 0),
        ([E_] * 3 + [W_] + [E_] * 12 + [N_] * 14, {}, "away", 0, 1),
        ([E_] * 14 + [N_] * 14, {"formations": 3}, "formations", 0, 0),
        ([E_] * 10, {"goal": False}, "cap", 0, 0),
    ],
)
def test_classify_puts_each_failure_down_to_its_cause(moves, kw, cause, clipped, away):
    r = probe_policy.classify(FAKE_RUN, _probe(moves, **kw))
    assert r["cause"] == cause and r["optimal"] == (cause is None)
    assert r["steps"] == len(moves) and r["opt"] == 28
    assert r["clipped_moves"] == clipped and r["away_moves"] == away
    assert r["extra_formations"] == kw.get("formations", 2) - 2  # ceil(28 / 20) = 2
    assert r["fewest_formations"] == (cause in (None, "wall", "away"))


def test_frozen_summary_shares():
    moves = [[E_] * 14 + [N_] * 14, [E_] * 14 + [(0.04, 0.0)] + [N_] * 14, [E_] * 10]
    probes = [probe_policy.classify(FAKE_RUN, _probe(m)) for m in moves[:2]]
    probes.append(probe_policy.classify(FAKE_RUN, _probe(moves[2], goal=False)))
    f = probe_policy.frozen_summary(probes)
    assert f["optimal"] == pytest.approx(1 / 3) and f["fewest_formations"] == pytest.approx(2 / 3)
    assert f["cause_wall"] == pytest.approx(1 / 3) and f["cause_cap"] == pytest.approx(1 / 3)
    assert f["clipped_moves"] == pytest.approx(1 / 3) and f["extra_formations"] == {0: 3}
    # Without TCS formations count moves, so the fewest-[M] share is not defined.
    xcs = types.SimpleNamespace(env_params=GridParams(), config=XCSFConfig(net="mlp", tcs=False))
    plain = [probe_policy.classify(xcs, _probe(m, formations=28)) for m in moves[:2]]
    assert [p["fewest_formations"] for p in plain] == [None, None]
    assert [p["optimal"] for p in plain] == [True, False]
    assert np.isnan(probe_policy.frozen_summary(plain)["fewest_formations"])


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory):
    config = XCSFConfig(net="mlp", N=60, max_hidden=4, tcs=True)
    run = Run("gridworld", config, seeds=[3, 4], n_trials=4, env_params=GridParams(max_steps=40))
    run.run(progress=False)
    path = tmp_path_factory.mktemp("probes") / "mlp.final.ckpt"
    run.save(path)
    return path


def _by_hand(run: Run, seed_index: int, key: int) -> dict:
    """One probe stepped one step at a time, counted here."""
    steps = clipped = 0
    for before, after, out in run.play_steps(seed_index, key, mode=xcsf.PROBE):
        steps += 1
        if not bool(out.done):
            moved = np.abs(np.asarray(after.env_state.pos) - np.asarray(before.env_state.pos))
            clipped += bool(moved.sum() < STEP - 1e-6)
    opt, forms = int(out.opt), int(out.formations)
    optimal = bool(out.goal) and steps == opt and forms == -(-opt // run.config.timeout)
    return {"steps": steps, "formations": forms, "clipped_moves": clipped, "optimal": optimal}


@pytest.mark.slow
def test_replay_matches_the_probe_stepped_by_hand(ckpt):
    run = Run.load(ckpt)
    for si in range(2):
        replayed = probe_policy.replay(run, si, 3)
        for key, r in enumerate(replayed):
            assert {k: r[k] for k in ("steps", "formations", "clipped_moves", "optimal")} == (
                _by_hand(run, si, key)
            )


@pytest.mark.slow
def test_main_reports_frozen_recorded_and_followed_figures(ckpt, tmp_path, capsys):
    before = ckpt.read_bytes()
    out = tmp_path / "report.json"
    argv = [str(ckpt), "--probes", "3", "--follow", "2", "--follow-probes", "2"]
    report = probe_policy.main([*argv, "--out", str(out)])
    assert ckpt.read_bytes() == before  # following runs on a copy; nothing is saved
    saved = json.loads(out.read_text())
    assert saved["seeds"] == json.loads(json.dumps(report))
    run = Run.load(ckpt)
    for si, r in enumerate(report):
        f = r["frozen"]
        shares = [f["optimal"]] + [f[f"cause_{c}"] for c in probe_policy.CAUSES]
        assert sum(shares) == pytest.approx(1.0)
        assert f["optimal"] == np.mean([_by_hand(run, si, k)["optimal"] for k in range(3)])
        assert r["recorded"]["probes"] == len(run.curves[si]["probe_optimal"])
        assert r["follow"]["trials"] == 2
        assert set(r["follow"]["shares"]) <= {0.0, 0.5, 1.0}
    text = capsys.readouterr().out
    assert "frozen policy over 3 replayed probes" in text and "2 more trials" in text


@pytest.mark.slow
def test_bad_arguments_raise(tmp_path, ckpt):
    with pytest.raises(ValueError, match="--probes"):
        probe_policy.main([str(ckpt), "--probes", "0"])
    with pytest.raises(ValueError, match="--follow-probes"):
        probe_policy.main([str(ckpt), "--follow-probes", "0"])
    with pytest.raises(ValueError, match="does not exist"):
        probe_policy.main([str(tmp_path / "missing.ckpt")])
    config = XCSFConfig(net="mlp", N=60, max_hidden=4)
    run = Run("gridworld", config, seeds=[0], n_trials=2, probes=False)
    run.save(tmp_path / "noprobes.ckpt")
    with pytest.raises(ValueError, match="probes"):
        probe_policy.main([str(tmp_path / "noprobes.ckpt")])


@pytest.mark.slow
def test_follow_extends_a_finished_run_past_its_end(ckpt):
    run = Run.load(ckpt)
    assert (run.trials_done >= run.total_trials).all()  # the fixture's run is finished
    done = run.trials_done.copy()
    shares = probe_policy.follow(run, 7, 1)
    assert [len(s) for s in shares] == [7, 7]
    assert (run.trials_done >= done + 7).all()
    # The schedule goes on as in a longer run: every ended trial lands in one of the curves, and
    # probes keep following exploit trials.
    kinds = ("explore_steps", "exploit_steps", "probe_steps")
    for before, after, n0, n1 in zip(
        Run.load(ckpt).curves, run.curves, done, run.trials_done, strict=True
    ):
        grown = [len(after[k]) - len(before[k]) for k in kinds]
        assert sum(grown) == n1 - n0 and min(grown) >= 2
        assert len(after["probe_steps"]) in (
            len(after["exploit_steps"]) - 1,
            len(after["exploit_steps"]),
        )
