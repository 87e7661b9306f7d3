"""What a Khepera run's greedy policy does near walls: the learnt actions set against the reference
rule (`experiments.khepera.reference_action`), step by step, on the same readings.

    python -m experiments.analysis.khepera_policy results/<run>/snn.final.ckpt --trials 8

For each seed of a Khepera checkpoint (`jaxlcs.runner.Run.save`), `--trials` greedy exploit
trials (keys 0, 1, ...) are replayed on a copy of the seed's state (`Run.play`; the copy's updates
are discarded). Every control period is put in one of two kinds by the reading the learner saw:

- near: one of the learner's IR inputs (sensors 0, 2, 5) reads above `--ir` (0.05, a wall within
  about 9.5 mm): the reference turns away from the side that reads the most;
- free: no IR input above `--ir`: the reference drives forward.

Per seed it reports the trials' goal share, actions, [M] formations and bumps; the actions'
shares (forward / left / right) and how often the action changes from one period to the next;
the share of near periods where the learner turned as the reference would, turned the other way
or drove on, and the share of free periods it drove forward; and the share of bumps that an IR
reading above `--ir` announced in the `--warn` periods up to and including the one that bumped
(a bump no reading announced cannot be avoided from these inputs), and the share of bumps that
repeat the previous one (`khepera.repeats_last_bump`: reversed off a wall, the robot drove back
into it); and the forward share of the `--after` actions after each bump (10, the bump-turn
rule's turn; cut at the next bump) and their mean net turn per bump (turns one way less turns
the other: the rule's is 10), which say whether the learner answers a bump; and of the bumps a
side input (sensor 0 or 5) announced in the `--warn` periods, the share whose aftermath turned
net away from that side, as the bump-turn rule does, or toward it; and the same of all the bumps
by the bumper that fired. The learner's six inputs do not show that bumper; the replay reads it
from the env state: a plain "khepera" run is replayed on "khepera-bump-tracked", the same world
whose state tracks the bumpers (`Run.load`'s env_name), and the `khepera-bump-inputs` ablation
tracks them already. The paper
describes its robot as turning "in response to IR sensors highly activating" with turns
"interspersed within a majority of forward actions" (Sect. 9).

`--membranes reset` replays the same population with fresh membranes at every evaluation (the
`tcs_membranes` ablation; `Run.load`'s config_changes), to show what the carried spiking state
does to the actions. `--reference` also runs the reference rule, the waypoint floor
(`khepera.waypoint_action`, which reads the true pose) and the rule with a turn after each bump
(`khepera.reference_reports`) from as many fresh starts, in the run's arena and timeout. A
trial's last row is left out of the action figures: `Run.play`'s state after it is the next
trial's start. Prints a table and writes the figures as JSON (default: <checkpoint>.policy.json).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from envs.khepera import KheperaParams
from envs.khepera.env import FORWARD, LEFT, RIGHT
from experiments import khepera
from experiments.common import format_table, read_checkpoint, require_at_least, write_json
from jaxlcs.config import TCS_MEMBRANES
from jaxlcs.runner import Run

WARN = 5  # periods (about 2.4 cm at full speed) before a bump that count as its warning
#: Replay envs that track the bumpers (`envs.khepera.KheperaBumpInputsEnv`) for runs whose env
#: does not: the same world for the same keys.
TRACKED = {"khepera": "khepera-bump-tracked"}
ACTIONS = {"forward": FORWARD, "left": LEFT, "right": RIGHT}


def _policy_record(before, after, out):
    """One greedy step: the reading the learner saw, the action it took, whether it bumped, and
    the bumpers of the last bump (zeros where the env does not track them)."""
    return {
        "obs": before.obs,
        "action": after.action,
        "bump": after.end_set,
        "fired": getattr(after.env_state, "side", jnp.zeros(2)),
        "xy": after.env_state.data.qpos[:2],  # where the step (and a bump's reverse) left it
        "formations": out.formations,
        "goal": out.goal,
    }


def trial_stats(
    record: dict, ir_threshold: float, warn: int, after: int = khepera.BUMP_TURN_ACTIONS
) -> dict:
    """Counts over one replayed trial (the rows `Run.play` gives for `_policy_record`); sums, so
    trials pool by adding them (`pooled`). `after`: how many actions after each bump (up to and
    including the next bump's) count as its aftermath, where the bump-turn rule turns."""
    require_at_least("warn", warn, 1)
    require_at_least("after", after, 1)
    rows = len(record["goal"]) - 1  # the last row's `after` is the next trial's start
    obs = np.asarray(record["obs"], float)[:rows]
    action = np.asarray(record["action"], int)[:rows]
    bump = np.asarray(record["bump"], bool)[:rows]
    ref = np.asarray(khepera.reference_action(obs, ir_threshold)) if rows else np.zeros(0, int)
    near = ref != FORWARD  # the rule turns exactly where an IR input reads above the threshold
    turn = action != FORWARD
    at = np.flatnonzero(bump)
    warned = [near[max(0, b - warn + 1) : b + 1].any() for b in at]
    xy = np.asarray(record["xy"], float)
    pairs = zip(at[:-1], at[1:], strict=True)
    repeats = [bool(khepera.repeats_last_bump(xy[b], b, xy[a], a)) for a, b in pairs]
    # The actions a bump's reverse leaves to the learner: rows b+1 .. b+after, cut at the next bump.
    ends = np.minimum(at + after, np.append(at[1:], rows - 1)[: len(at)])
    aftermath = [action[b + 1 : e + 1] for b, e in zip(at, ends, strict=True)]
    net = np.array([(a == RIGHT).sum() - (a == LEFT).sum() for a in aftermath], int)
    # The side a bump came from, where a side input (sensor 0 left, 5 right) read above the
    # threshold in its warning window: away from it is right for the left, left for the right.
    side = [obs[max(0, b - warn + 1) : b + 1, [0, 2]].max(axis=0) for b in at]
    sided = np.array([w.max() > ir_threshold for w in side], bool)
    away = np.array([1 if w[0] >= w[1] else -1 for w in side], int)  # +1: right is away
    # The bumper that fired (the state after the bump's step; all zeros where it is not tracked),
    # for the bumps on one bumper with a counted row after them.
    fired = np.asarray(record.get("fired", np.zeros((rows + 1, 2))), float)[at]
    fired_side = (at + 1 < rows) & (fired[:, 0] != fired[:, 1])
    fired_away = np.where(fired[:, 0] > 0, 1, -1)  # B1 front-left fired: right is away
    return {
        "trials": 1,
        "goal": int(bool(record["goal"][-1])),
        "actions": len(record["goal"]),
        "formations": int(record["formations"][-1]),
        "rows": rows,
        **{name: int((action == a).sum()) for name, a in ACTIONS.items()},
        "changes": int((action[1:] != action[:-1]).sum()),
        "near": int(near.sum()),
        "near_as_reference": int((near & (action == ref)).sum()),
        "near_other_turn": int((near & turn & (action != ref)).sum()),
        "near_forward": int((near & ~turn).sum()),
        "free": int((~near).sum()),
        "free_forward": int((~near & ~turn).sum()),
        "bumps": int(bump.sum()),
        "bumps_warned": int(sum(warned)),
        "bumps_repeated": int(sum(repeats)),
        "after_bump": int(sum(len(a) for a in aftermath)),
        "after_bump_forward": int(sum((a == FORWARD).sum() for a in aftermath)),
        # Turns one way less turns the other, per bump: the bump-turn rule's is `after` (uncut).
        "after_bump_net_turn": int(np.abs(net).sum()),
        # Of the bumps a side input announced, those whose aftermath turned net away, or toward;
        # the same for the bumps by the bumper that fired (where the replay tracks it).
        **_away_toward("bumps_sided", "", net, sided, away),
        **_away_toward("bumps_fired", "_fired", net, fired_side, fired_away),
    }


def _away_toward(known_key: str, suffix: str, net, known, away) -> dict:
    """Counts of the bumps whose side is `known` and of those among them whose aftermath's net
    turn (`net`, +1 per right) went `away` (+1: right is away) or toward."""
    return {
        known_key: int(known.sum()),
        f"after_bump_away{suffix}": int((known & (net * away > 0)).sum()),
        f"after_bump_toward{suffix}": int((known & (net * away < 0)).sum()),
    }


def pooled(stats: list[dict]) -> dict:
    """Sums over trials (`trial_stats`) and the shares and per-trial means built from them."""
    total = {k: sum(s[k] for s in stats) for k in stats[0]}
    n = total["trials"]

    def share(a, b):
        return total[a] / total[b] if total[b] else float("nan")

    return {
        **total,
        "goal_share": total["goal"] / n,
        "mean_actions": total["actions"] / n,
        "mean_formations": total["formations"] / n,
        "mean_bumps": total["bumps"] / n,
        **{f"{name}_share": share(name, "rows") for name in ACTIONS},
        "change_rate": total["changes"] / max(total["rows"] - n, 1),
        "near_share": share("near", "rows"),
        "near_as_reference_share": share("near_as_reference", "near"),
        "near_other_turn_share": share("near_other_turn", "near"),
        "near_forward_share": share("near_forward", "near"),
        "free_forward_share": share("free_forward", "free"),
        "bumps_warned_share": share("bumps_warned", "bumps"),
        "bumps_repeated_share": share("bumps_repeated", "bumps"),
        "after_bump_forward_share": share("after_bump_forward", "after_bump"),
        "after_bump_mean_net_turn": share("after_bump_net_turn", "bumps"),
        "after_bump_away_share": share("after_bump_away", "bumps_sided"),
        "after_bump_toward_share": share("after_bump_toward", "bumps_sided"),
        "after_bump_away_fired_share": share("after_bump_away_fired", "bumps_fired"),
        "after_bump_toward_fired_share": share("after_bump_toward_fired", "bumps_fired"),
    }


def replay(
    run: Run, seed_index: int, n_trials: int, ir_threshold: float, warn: int, after: int
) -> dict:
    """`pooled` stats of n_trials greedy trials (keys 0, 1, ...) on the seed's frozen state."""
    return pooled(
        [
            trial_stats(run.play(_policy_record, seed_index, k), ir_threshold, warn, after)
            for k in range(n_trials)
        ]
    )


def check_run(run: Run, path) -> None:
    if not isinstance(run.env_params, KheperaParams):
        raise ValueError(f"{path}: khepera_policy needs a Khepera run, got env {run.env_name!r}")


def check_settings(
    trials: int, ir: float, warn: int, after: int = khepera.BUMP_TURN_ACTIONS, flags: bool = False
) -> None:
    """`ValueError` for a replay setting out of range, naming the command-line flag when `flags`
    (from `main`) and the keyword otherwise (library callers of `policy_report`)."""
    name = (lambda n: f"--{n}") if flags else (lambda n: n)
    require_at_least(name("trials"), trials, 1)
    require_at_least(name("warn"), warn, 1)
    require_at_least(name("after"), after, 1)
    if not 0 < ir < 1:
        raise ValueError(
            f"{name('ir')} must be in (0, 1) (IR inputs are scaled to [0, 1]), got {ir}"
        )


def policy_report(
    checkpoint,
    trials: int = 8,
    ir: float = khepera.REFERENCE_IR,
    warn: int = WARN,
    membranes=None,
    reference: bool = False,
    after: int = khepera.BUMP_TURN_ACTIONS,
) -> dict:
    """Every seed's `replay` of a Khepera checkpoint (membranes as the run had them, or
    `membranes` "persist" / "reset"), with the settings: what `main` prints and saves. With
    `reference`, also the reference rule, the waypoint floor and the bump-turn rule over `trials`
    fresh starts in the run's arena and timeout (`khepera.reference_reports`)."""
    check_settings(trials, ir, warn, after)
    trained_on = read_checkpoint(checkpoint)["env"]  # a ValueError for a missing file
    changes = {"tcs_membranes": membranes} if membranes else None
    # A plain run is rebuilt once, on its twin that keeps the bumpers in its state.
    run = Run.load(checkpoint, changes, env_name=TRACKED.get(trained_on))
    check_run(run, checkpoint)
    seeds = [
        {
            "seed": int(seed),
            "trials_done": int(run.trials_done[si]),
            **replay(run, si, trials, ir, warn, after),
        }
        for si, seed in enumerate(run.seeds)
    ]
    out = {
        "checkpoint": str(checkpoint),
        "env": run.trained_on,
        "replay_env": run.env_name,
        "net": run.config.net,
        "tcs": run.config.tcs,
        "timeout": run.config.timeout,
        "trials": trials,
        "ir": ir,
        "warn": warn,
        "after": after,
        "membranes": run.config.tcs_membranes,
        "seeds": seeds,
    }
    if reference:
        out.update(khepera.reference_reports(run.env_params, trials, run.config.timeout, ir))
    return out


def format_report(out: dict) -> str:
    """`policy_report` as text: a heading and one row per seed."""
    header = ["seed", "trials", "goal", "actions", "[M]", "bumps", "F/L/R", "changes"]
    header += ["near", "near: as ref / other turn / on", "free: on", "bumps warned", "repeated"]
    header += ["after bump: on / net turn", "away / toward"]
    fired = any(r["bumps_fired"] for r in out["seeds"])  # a replay that tracks the bumpers
    if fired:
        header += ["bumper fired: away / toward"]

    def pcts(r, *keys):
        return " / ".join(khepera.pct_text(r[k]) for k in keys)

    fired_keys = ("after_bump_away_fired_share", "after_bump_toward_fired_share")
    rows = [
        [
            str(r["seed"]),
            str(r["trials_done"]),
            khepera.pct_text(r["goal_share"]),
            f"{r['mean_actions']:.0f}",
            f"{r['mean_formations']:.1f}",
            f"{r['mean_bumps']:.1f}",
            "/".join(khepera.pct_text(r[f"{a}_share"]) for a in ACTIONS),
            khepera.pct_text(r["change_rate"]),
            khepera.pct_text(r["near_share"]),
            pcts(r, *(f"near_{k}_share" for k in ("as_reference", "other_turn", "forward"))),
            khepera.pct_text(r["free_forward_share"]),
            khepera.pct_text(r["bumps_warned_share"]),
            khepera.pct_text(r["bumps_repeated_share"]),
            f"{pcts(r, 'after_bump_forward_share')} / {r['after_bump_mean_net_turn']:.1f}",
            pcts(r, "after_bump_away_share", "after_bump_toward_share"),
            *([pcts(r, *fired_keys)] if fired else []),
        ]
        for r in out["seeds"]
    ]
    text = (
        f"{out['checkpoint']}: {out['env']}, {out['net']}, tcs={out['tcs']}, membranes "
        f"{out['membranes']}\ngreedy policy over {out['trials']} replayed trials per seed (near: "
        f"IR > {out['ir']}):\n{format_table(header, rows)}"
    )
    refs = {k: out[k] for k in khepera.REFERENCE_KEYS if k in out}
    for line in khepera.reference_lines(refs):
        text += f"\nfresh starts, {line}"
    return text


def main(argv: list[str] | None = None) -> list[dict]:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("checkpoint", type=Path, help="a Khepera Run checkpoint (.ckpt)")
    ap.add_argument("--trials", type=int, default=8, help="greedy trials replayed per seed")
    ap.add_argument(
        "--ir", type=float, default=khepera.REFERENCE_IR, help="IR reading that counts as near"
    )
    ap.add_argument("--warn", type=int, default=WARN, help="periods before a bump that warn of it")
    ap.add_argument(
        "--after",
        type=int,
        default=khepera.BUMP_TURN_ACTIONS,
        help="actions after a bump (cut at the next) whose forward share is reported",
    )
    ap.add_argument(
        "--reference",
        action="store_true",
        help="also run the reference rule, the waypoint floor (reads the true pose) and the rule "
        "with a turn after each bump for --trials fresh starts each (their own trials)",
    )
    ap.add_argument(
        "--membranes",
        choices=TCS_MEMBRANES,
        help="replay with the membranes carried through the trial (persist, SPEC 2.7) or fresh "
        "at every evaluation (reset, an ablation); default: the run's own config",
    )
    ap.add_argument("--out", type=Path, help="JSON report (default: <checkpoint>.policy.json)")
    args = ap.parse_args(argv)
    check_settings(args.trials, args.ir, args.warn, args.after, flags=True)
    out = policy_report(
        args.checkpoint,
        args.trials,
        args.ir,
        args.warn,
        args.membranes,
        args.reference,
        args.after,
    )
    print(format_report(out))
    path = args.out or args.checkpoint.with_suffix(".policy.json")
    write_json(path, out)
    print(f"report: {path}")
    return out["seeds"]


if __name__ == "__main__":
    main(sys.argv[1:])
