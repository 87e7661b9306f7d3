"""Stability metric (SPEC 5.2), summaries and the t-test helper, against hand-built cases."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import t as student_t

from jaxlcs.metrics import (
    first_streak,
    longest_streak,
    optimal_probes,
    probe_is_optimal,
    probe_trial_index,
    stabilised_text,
    summarise,
    time_to_stability,
    ttest,
)

W = 50


def _seq(*parts: tuple[bool, int]) -> np.ndarray:
    return np.concatenate([np.full(n, v, dtype=bool) for v, n in parts])


def _reference_first_streak(optimal, window):
    """Plain loop: probe index where the first run of `window` Trues begins, or -1."""
    run = 0
    for k, ok in enumerate(optimal):
        run = run + 1 if ok else 0
        if run == window:
            return k - window + 1
    return -1


def test_probe_index_follows_its_exploit_trial():
    # Walk the alternation explore, exploit(+probe), ... and note the trial each probe follows.
    followed = []
    for trial in range(40):
        is_exploit = trial % 2 == 1  # explore comes first (SPEC 1.1)
        if is_exploit:
            followed.append(trial)
    assert [probe_trial_index(k) for k in range(len(followed))] == followed
    np.testing.assert_array_equal(probe_trial_index(np.arange(20)), followed)


def test_streak_at_start():
    t, ok = time_to_stability(_seq((True, 60)), W)
    assert (int(t), bool(ok)) == (1, True)


def test_streak_in_middle():
    t, ok = time_to_stability(_seq((False, 10), (True, 50), (False, 5)), W)
    assert (int(t), bool(ok)) == (2 * 10 + 1, True)


def test_never_stable():
    t, ok = time_to_stability(np.zeros(300, dtype=bool), W)
    assert (int(t), bool(ok)) == (-1, False)


def test_streak_of_49_then_break():
    t, ok = time_to_stability(_seq((True, 49), (False, 1), (True, 49)), W)
    assert (int(t), bool(ok)) == (-1, False)
    # A full streak after the break counts from its own start, probe 50.
    t, ok = time_to_stability(_seq((True, 49), (False, 1), (True, 50)), W)
    assert (int(t), bool(ok)) == (2 * 50 + 1, True)


def test_streak_ending_at_last_probe_and_short_runs():
    t, ok = time_to_stability(_seq((False, 7), (True, 50)), W)
    assert (int(t), bool(ok)) == (15, True)
    t, ok = time_to_stability(np.ones(49, dtype=bool), W)
    assert (int(t), bool(ok)) == (-1, False)


def test_batched_numpy_and_jax_agree():
    seqs = np.stack(
        [
            _seq((True, 60)),
            _seq((False, 10), (True, 50)),
            np.zeros(60, dtype=bool),
        ]
    )
    expect = np.array([1, 21, -1], dtype=np.int32)
    t, ok = time_to_stability(seqs, W)
    assert isinstance(t, np.ndarray)
    np.testing.assert_array_equal(t, expect)
    np.testing.assert_array_equal(ok, [True, True, False])
    tj, okj = jax.jit(lambda o: time_to_stability(o, W))(jnp.asarray(seqs))
    assert isinstance(tj, jax.Array)
    np.testing.assert_array_equal(np.asarray(tj), expect)
    np.testing.assert_array_equal(np.asarray(okj), [True, True, False])


@settings(max_examples=60, deadline=None)
@given(st.lists(st.booleans(), min_size=0, max_size=40), st.integers(1, 8))
def test_first_streak_matches_loop(bits, window):
    start, found = first_streak(np.array(bits, dtype=bool), window)
    ref = _reference_first_streak(bits, window)
    assert int(start) == ref
    assert bool(found) == (ref >= 0)


def test_summarise_reports_dropped_seeds():
    s = summarise([10.0, -1.0, 30.0, math.nan], valid=[True, False, True, True])
    assert s["values"] == [10.0, None, 30.0, None]
    assert s["n"] == 2 and s["n_seeds"] == 4
    assert s["mean"] == 20.0
    assert math.isclose(s["std"], math.sqrt(((10 - 20) ** 2 + (30 - 20) ** 2) / 1))
    empty = summarise([-1.0, -1.0], valid=[False, False])
    assert empty["mean"] is None and empty["std"] is None and empty["n"] == 0
    assert stabilised_text(2, 4) == "2 of 4 seeds stabilised"


def _hand_t(a, b, pooled):
    """t statistic and degrees of freedom by the textbook formulas (Student or Welch)."""
    n1, n2 = len(a), len(b)
    m1, m2 = sum(a) / n1, sum(b) / n2
    v1 = sum((x - m1) ** 2 for x in a) / (n1 - 1)
    v2 = sum((x - m2) ** 2 for x in b) / (n2 - 1)
    if pooled:
        sp2 = ((n1 - 1) * v1 + (n2 - 1) * v2) / (n1 + n2 - 2)
        return (m1 - m2) / math.sqrt(sp2 * (1 / n1 + 1 / n2)), n1 + n2 - 2
    se1, se2 = v1 / n1, v2 / n2
    df = (se1 + se2) ** 2 / (se1**2 / (n1 - 1) + se2**2 / (n2 - 1))
    return (m1 - m2) / math.sqrt(se1 + se2), df


def test_ttest_against_hand_formula():
    a = [1.0, 2.0, 3.0, 4.0]
    b = [2.0, 4.0, 6.0, 8.0, 10.0]
    t, p, n1, n2 = ttest(a, b)
    assert (n1, n2) == (4, 5)
    # Means 2.5 and 6, variances 5/3 and 10, pooled variance (5 + 40) / 7.
    assert math.isclose(t, -3.5 / math.sqrt(45 / 7 * (1 / 4 + 1 / 5)), rel_tol=1e-12)
    t_hand, df = _hand_t(a, b, pooled=True)
    assert math.isclose(t, t_hand, rel_tol=1e-12)
    assert math.isclose(p, 2 * student_t.sf(abs(t_hand), df), rel_tol=1e-9)
    tw, pw, _, _ = ttest(a, b, equal_var=False)
    tw_hand, dfw = _hand_t(a, b, pooled=False)
    assert math.isclose(tw, tw_hand, rel_tol=1e-12)
    assert math.isclose(pw, 2 * student_t.sf(abs(tw_hand), dfw), rel_tol=1e-9)


def test_ttest_drops_nan_and_unstabilised_seeds():
    a = [1.0, 2.0, math.nan, 3.0, 4.0, -1.0]
    valid_a = [True, True, True, True, True, False]
    b = [2.0, 4.0, 6.0, 8.0, 10.0]
    t, p, n1, n2 = ttest(a, b, valid_a=valid_a)
    assert (n1, n2) == (4, 5)
    assert math.isclose(t, _hand_t([1.0, 2.0, 3.0, 4.0], b, pooled=True)[0], rel_tol=1e-12)
    t, p, n1, n2 = ttest([1.0, math.nan], b)
    assert math.isnan(t) and math.isnan(p) and (n1, n2) == (1, 5)


def test_longest_streak_of_hand_made_rows():
    rows = np.array([[1, 1, 0, 1, 1, 1, 0], [0, 0, 0, 0, 0, 0, 0], [1, 1, 1, 1, 1, 1, 1]], bool)
    np.testing.assert_array_equal(longest_streak(rows), [3, 0, 7])
    with pytest.raises(ValueError, match="seeds, probes"):
        longest_streak(rows[0])


def _probe_curves(steps, opt, goal, formations):
    return {
        "probe_steps": steps,
        "probe_opt": opt,
        "probe_goal": goal,
        "probe_formations": formations,
    }


def test_optimal_probes_under_both_readings_of_a_tcs_optimum():
    # timeout 20: n* 28 or 29 needs 2 formations, n* 41 needs 3.
    curves = _probe_curves(
        steps=[28, 30, 29, 28, 200, 41],
        opt=[28, 28, 29, 28, 29, 41],
        goal=[True, True, True, True, False, True],
        formations=[2, 2, 3, 2, 2, 3],
    )
    moves = [True, False, False, True, False, True]
    formations = [True, True, False, True, False, True]
    np.testing.assert_array_equal(optimal_probes(curves, 20, "moves", "exact"), moves)
    np.testing.assert_array_equal(optimal_probes(curves, 20, "formations"), formations)
    with pytest.raises(ValueError, match="criterion"):
        optimal_probes(curves, 20, "steps")
    with pytest.raises(ValueError, match="probe_formations"):
        optimal_probes({k: v for k, v in curves.items() if k != "probe_formations"}, 20)


def test_probe_rules_by_hand():
    # Step 0.05: the unjittered start needs 29 moves; jittered starts need 28 or 29.
    steps = np.array([28, 29, 29, 28, 30, 200, 27])
    opt = np.array([28, 28, 29, 29, 30, 29, 27])
    goal = np.array([True, True, True, True, True, False, True])
    exact = [True, False, True, False, True, False, True]  # steps == opt at the goal
    unjittered = [True, True, True, True, False, False, True]  # steps <= 29 at the goal
    got = probe_is_optimal(goal, steps, opt, None, None, rule="exact")
    np.testing.assert_array_equal(got, exact)
    got = probe_is_optimal(goal, steps, opt, None, None, rule="unjittered", unjittered_opt=29)
    np.testing.assert_array_equal(got, unjittered)
    # The default rule is the unjittered one; without TCS no probe_formations is needed.
    curves = {"probe_steps": steps, "probe_opt": opt, "probe_goal": goal}
    np.testing.assert_array_equal(optimal_probes(curves, None, unjittered_opt=29), unjittered)
    np.testing.assert_array_equal(optimal_probes(curves, None, rule="exact"), exact)


def test_probe_rules_under_tcs():
    # timeout 20: the moves criterion also needs ceil(opt / 20) = 2 formations (3 for opt 41);
    # the formations criterion ignores the moves, so it is the same under either rule.
    curves = _probe_curves(
        steps=[29, 29, 30, 28, 41],
        opt=[28, 28, 28, 29, 41],
        goal=[True, True, True, True, True],
        formations=[2, 3, 2, 2, 3],
    )
    np.testing.assert_array_equal(
        optimal_probes(curves, 20, "moves", "unjittered", 29), [True, False, False, True, False]
    )
    np.testing.assert_array_equal(
        optimal_probes(curves, 20, "moves", "exact"), [False, False, False, False, True]
    )
    for rule in ("exact", "unjittered"):
        np.testing.assert_array_equal(
            optimal_probes(curves, 20, "formations", rule), [True, False, True, True, True]
        )


def test_bad_probe_rule_and_count_raise():
    with pytest.raises(ValueError, match=r"rule must be one of \('unjittered', 'exact'\)"):
        probe_is_optimal(True, 29, 29, None, None, rule="fewest")
    with pytest.raises(ValueError, match="unjittered_opt"):
        probe_is_optimal(True, 29, 29, None, None, rule="unjittered")
    with pytest.raises(ValueError, match=r"count must be one of \('all', 'explore'\)"):
        time_to_stability(np.ones(60, bool), W, count="learning")
    with pytest.raises(ValueError, match="count"):
        probe_trial_index(3, "exploit")


def test_stability_counted_over_explore_trials_by_hand():
    # Probes 0-6 miss, 7-56 are optimal: probe 7 follows exploit trial 2*7 + 1 = 15 (explore +
    # exploit, 0-based) and explore trial 7 (explore trials only); a second seed never streaks.
    seqs = np.stack([_seq((False, 7), (True, 50), (False, 3)), _seq((True, 49), (False, 11))])
    t, ok = time_to_stability(seqs, W)
    np.testing.assert_array_equal(t, [15, -1])
    np.testing.assert_array_equal(ok, [True, False])
    t, ok = time_to_stability(seqs, W, count="explore")
    np.testing.assert_array_equal(t, [7, -1])
    np.testing.assert_array_equal(ok, [True, False])
    assert probe_trial_index(7, "explore") == 7 and probe_trial_index(7) == 15
    tj, _ = jax.jit(lambda o: time_to_stability(o, W, count="explore"))(jnp.asarray(seqs))
    np.testing.assert_array_equal(np.asarray(tj), [7, -1])
