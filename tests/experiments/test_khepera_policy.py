"""The Khepera policy diagnostic: counts on a hand-built trial (expected values worked out by hand
from the rows), refusals, and (slow) a replay of a tiny run checked against its trajectory."""

import json
import types

import numpy as np
import pytest

from envs.gridworld import GridParams
from envs.khepera.env import FORWARD, LEFT, RIGHT
from experiments import khepera
from experiments.analysis import khepera_policy
from jaxlcs.runner import Run

F, L, R = FORWARD, LEFT, RIGHT


def _trial():
    """Seven rows as `Run.play` gives them for `_policy_record`; the last is the next trial's."""
    z = [0.0] * 6
    obs = np.array(
        [
            z,  # free
            [0.0, 0.0, 0.3, 0, 0, 0],  # right-hand IR 5 the most: the reference turns left
            [0.2, 0.0, 0.0, 0, 0, 0],  # left-hand IR 0: the reference turns right
            [0.0, 0.1, 0.0, 0, 0, 0],  # front IR 2: the reference turns right
            z,
            z,
            z,
        ],
        np.float32,
    )
    return {
        "obs": obs,
        "action": np.array([F, L, L, F, R, F, R]),
        "bump": np.array([0, 0, 0, 1, 0, 1, 1], bool),
        "formations": np.array([1, 1, 1, 1, 2, 2, 3]),
        "goal": np.array([0, 0, 0, 0, 0, 0, 1], bool),
        # Where each step left the robot: the bump at row 5 lands 0.05 m from row 3's.
        "xy": np.array(
            [[0.4, 0.5], [0.45, 0.5], [0.5, 0.5], [0.5, 0.5], [0.52, 0.5], [0.55, 0.5], [0.6, 0.5]]
        ),  # fmt: skip
    }


def test_trial_stats_count_what_the_learner_did_against_the_reference():
    s = khepera_policy.trial_stats(_trial(), ir_threshold=0.05, warn=2)
    # Six rows count (the seventh is the next trial's start): actions F L L F R F.
    assert (s["rows"], s["actions"], s["goal"], s["formations"]) == (6, 7, 1, 3)
    assert (s["forward"], s["left"], s["right"]) == (3, 2, 1)
    assert s["changes"] == 4  # F>L, L>F, F>R, R>F
    # Near rows 1-3: left as the reference, left where it turns right, forward where it turns.
    assert (s["near"], s["near_as_reference"], s["near_other_turn"], s["near_forward"]) == (
        3, 1, 1, 1)  # fmt: skip
    assert (s["free"], s["free_forward"]) == (3, 2)
    # Bumps at rows 3 (IR near at row 3) and 5 (rows 4-5 free); row 6's is not counted.
    assert (s["bumps"], s["bumps_warned"]) == (2, 1)
    assert khepera_policy.trial_stats(_trial(), 0.05, warn=3)["bumps_warned"] == 2
    # Row 5's bump is 2 actions and 0.05 m from row 3's: it repeats it. Moved 0.3 m, it does not.
    assert s["bumps_repeated"] == 1
    far = _trial()
    far["xy"][5] = [0.8, 0.5]
    assert khepera_policy.trial_stats(far, 0.05, warn=2)["bumps_repeated"] == 0
    # A higher threshold leaves only row 1 near.
    high = khepera_policy.trial_stats(_trial(), 0.25, warn=2)
    assert (high["near"], high["near_as_reference"], high["free_forward"]) == (1, 1, 3)


def test_trial_stats_count_the_actions_after_each_bump():
    # Bumps at rows 3 and 5 of the six counted rows (actions F L L F R F).
    # after=1: row 4 (R) follows the first bump; nothing counted follows the second.
    s = khepera_policy.trial_stats(_trial(), 0.05, warn=2, after=1)
    assert (s["after_bump"], s["after_bump_forward"], s["after_bump_net_turn"]) == (1, 0, 1)
    # after=10: rows 4-5 (R, then F that bumped: cut there), then nothing.
    s = khepera_policy.trial_stats(_trial(), 0.05, warn=2, after=10)
    assert (s["after_bump"], s["after_bump_forward"], s["after_bump_net_turn"]) == (2, 1, 1)
    # A left after the right cancels it: rows 4-5 become R, L (row 5 still bumps).
    swung = _trial()
    swung["action"][5] = L
    assert khepera_policy.trial_stats(swung, 0.05, 2)["after_bump_net_turn"] == 0
    # Sides: with warn=2 the first bump's window (rows 2-3) has the left input high, so right
    # (its R) is away; with warn=3 (rows 1-3) the right input reads more, so R is toward. The
    # second bump's windows hold at most the front input: no side.
    s = khepera_policy.trial_stats(_trial(), 0.05, warn=2)
    assert (s["bumps_sided"], s["after_bump_away"], s["after_bump_toward"]) == (1, 1, 0)
    s = khepera_policy.trial_stats(_trial(), 0.05, warn=3)
    assert (s["bumps_sided"], s["after_bump_away"], s["after_bump_toward"]) == (1, 0, 1)
    # Without the tracked bumpers no bump's bumper is known. With them: the state after row 3's
    # bump holds B1 (front-left), so its aftermath's R is away; B2 makes it toward; both at once
    # give no side. Row 5's bump has no counted row after it.
    assert s["bumps_fired"] == 0
    for fired, expected in (([1, 0], (1, 1, 0)), ([0, 1], (1, 0, 1)), ([1, 1], (0, 0, 0))):
        tracked = _trial()
        tracked["fired"] = np.zeros((7, 2), np.float32)
        tracked["fired"][3:] = fired  # held from the bump's row on, as the env's state does
        tracked["fired"][5:] = [0, 1]  # row 5's bump: not counted
        s = khepera_policy.trial_stats(tracked, 0.05, warn=2)
        assert (s["bumps_fired"], s["after_bump_away_fired"], s["after_bump_toward_fired"]) == (
            expected)  # fmt: skip
    # Without bumps there is no aftermath.
    calm = _trial()
    calm["bump"][:] = False
    s = khepera_policy.trial_stats(calm, 0.05, warn=2)
    assert (s["bumps"], s["after_bump"], s["after_bump_forward"]) == (0, 0, 0)
    with pytest.raises(ValueError, match="after"):
        khepera_policy.trial_stats(_trial(), 0.05, 2, after=0)


def test_a_bump_repeats_the_last_when_near_it_and_soon_after():
    d, n = khepera.REPEAT_DISTANCE, khepera.REPEAT_ACTIONS
    last = np.array([0.5, -0.2])
    assert khepera.repeats_last_bump(last + [0.9 * d, 0], 10 + n, last, 10)
    assert not khepera.repeats_last_bump(last + [0.9 * d, 0], 11 + n, last, 10)  # too late
    assert not khepera.repeats_last_bump(last + [0, 1.1 * d], 20, last, 10)  # too far
    assert not khepera.repeats_last_bump(last, 20, last, -1)  # no bump before


def test_pooled_sums_trials_and_builds_shares():
    one = khepera_policy.trial_stats(_trial(), 0.05, 2)
    p = khepera_policy.pooled([one, one])
    assert p["trials"] == 2 and p["rows"] == 12 and p["goal_share"] == 1.0
    assert p["mean_actions"] == 7 and p["mean_formations"] == 3 and p["mean_bumps"] == 2
    assert p["forward_share"] == pytest.approx(0.5) and p["left_share"] == pytest.approx(1 / 3)
    assert p["change_rate"] == pytest.approx(8 / 10)  # 5 consecutive pairs per trial
    assert p["near_as_reference_share"] == pytest.approx(1 / 3)
    assert p["free_forward_share"] == pytest.approx(2 / 3)
    assert p["bumps_warned_share"] == pytest.approx(0.5)
    assert p["bumps_repeated_share"] == pytest.approx(0.5)
    assert p["after_bump_forward_share"] == pytest.approx(0.5)  # 2 of 4 rows
    assert p["after_bump_mean_net_turn"] == pytest.approx(0.5)  # 2 over 4 bumps
    assert (p["after_bump_away_share"], p["after_bump_toward_share"]) == (1.0, 0.0)
    free = _trial()
    free["obs"][:] = 0.0
    assert np.isnan(khepera_policy.pooled([khepera_policy.trial_stats(free, 0.05, 2)])[
        "near_as_reference_share"])  # fmt: skip


def test_refuses_other_envs_and_bad_flags(tmp_path):
    grid = types.SimpleNamespace(env_params=GridParams(), env_name="gridworld")
    with pytest.raises(ValueError, match="Khepera run"):
        khepera_policy.check_run(grid, "x.ckpt")
    with pytest.raises(ValueError, match="--trials"):
        khepera_policy.main(["x.ckpt", "--trials", "0"])
    with pytest.raises(ValueError, match="--ir"):
        khepera_policy.main(["x.ckpt", "--ir", "1.5"])
    with pytest.raises(ValueError, match="--warn"):
        khepera_policy.main(["x.ckpt", "--warn", "0"])
    with pytest.raises(ValueError, match="--after"):
        khepera_policy.main(["x.ckpt", "--after", "0"])
    with pytest.raises(ValueError, match="does not exist"):
        khepera_policy.main([str(tmp_path / "none.ckpt")])
    with pytest.raises(ValueError, match="warn"):
        khepera_policy.trial_stats(_trial(), 0.05, 0)
    # library callers get the keyword's name, not the flag's
    with pytest.raises(ValueError, match=r"^ir must be in \(0, 1\)"):
        khepera_policy.policy_report("x.ckpt", ir=0.0)
    with pytest.raises(ValueError, match=r"^trials must"):
        khepera_policy.policy_report("x.ckpt", trials=0)


@pytest.mark.slow
def test_replay_of_a_tiny_run_matches_its_greedy_trajectory(tmp_path):
    out = tmp_path / "kh"
    khepera.main(["--trials", "2", "--N", "40", "--max-steps", "60", "--no-progress",
                  "--out", str(out)])  # fmt: skip
    ckpt = out / "snn.final.ckpt"
    report = khepera_policy.main(
        [str(ckpt), "--trials", "2", "--reference", "--out", str(tmp_path / "p.json")]
    )
    (fresh,) = khepera_policy.main([str(ckpt), "--trials", "1", "--membranes", "reset",
                                    "--out", str(tmp_path / "r.json")])  # fmt: skip
    assert json.loads((tmp_path / "r.json").read_text())["membranes"] == "reset"
    assert fresh["trials"] == 1
    (r,) = report
    run = Run.load(ckpt)
    lengths = [len(khepera.greedy_trajectory(run, 0, k)) for k in range(2)]
    assert r["actions"] == sum(lengths) and r["rows"] == sum(lengths) - 2
    assert r["forward"] + r["left"] + r["right"] == r["rows"] == r["near"] + r["free"]
    assert r["near_as_reference"] + r["near_other_turn"] + r["near_forward"] == r["near"]
    assert 0 <= r["bumps_warned"] <= r["bumps"]
    assert r["after_bump_forward"] <= r["after_bump"] <= khepera.BUMP_TURN_ACTIONS * r["bumps"]
    assert r["after_bump_away"] + r["after_bump_toward"] <= r["bumps_sided"] <= r["bumps_warned"]
    # Replayed on the tracked twin of its env (same trial lengths above): every bump with a row
    # after it on one bumper has a known bumper.
    assert r["after_bump_away_fired"] + r["after_bump_toward_fired"] <= r["bumps_fired"]
    assert r["bumps_fired"] <= r["bumps"]
    saved = json.loads((tmp_path / "p.json").read_text())
    assert saved["after"] == khepera.BUMP_TURN_ACTIONS
    assert (saved["env"], saved["replay_env"]) == ("khepera", "khepera-bump-tracked")
    assert saved["seeds"][0]["rows"] == r["rows"]
    # The rule in the run's own arena: its 60-period cap (plus a bump's reverse) and timeout.
    ref = saved["reference"]
    assert ref["trials"] == 2 and ref["timeout"] == run.config.timeout
    assert max(ref["periods"]) <= 60 + run.env_params.reverse_max_steps
    floor = saved["waypoint"]
    assert floor["policy"] == "waypoint" and floor["timeout"] == run.config.timeout
    assert max(floor["periods"]) <= 60 + run.env_params.reverse_max_steps
    assert saved["bump_turn"]["policy"] == "bump-turn" and saved["bump_turn"]["trials"] == 2
