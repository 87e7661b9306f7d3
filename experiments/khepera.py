"""Spiking TCS N-XCSF driving the Khepera II robot to the light (paper Sect. 9).

    python -m experiments.khepera --quick     # a few short trials: minutes on 2 CPU cores
    python -m experiments.khepera --paper     # N = 3000, 500 trials (hours per seed on 2 cores)

The paper's settings (SPEC 5.5): N = 3000, 500 trials, each classifier born with 6 hidden neurons
whose links are enabled with p = 0.5, mu psi tau ~ U(0, 0.02] and omega ~ U(0, 1]; TCS with
phi 0.45, rho 0.005. The paper gives no Khepera timeout; 200 control periods (as the other
continuous tasks) is our reading [A], `--timeout` changes it. `--phi` changes the reward's
discount (an ablation: over ~75 formations the paper's 0.45 leaves e^(-0.45 * 75) * 1000, about
2e-12, of the goal's reward; docs/khepera.md). `--control-period` sets the seconds per action
(SPEC 5.5 [A], 64 ms by default; an ablation: eq. 7's e^(-rho * t_i) counts periods, so longer
ones discount the same drive less), keeping the timeout, the trial cap and the bump's reverse cap
at their lengths in seconds. A bump ends the action set (SPEC 5.5); `--bumper-half-width` sets
how far either side of its +-45 deg mount each bumper reaches (SPEC 5.5 [A], 45 deg by default;
others are an ablation). Steps-to-goal counts [M] formations (paper: about 75 at the start, near
optimal by 300 trials).

Besides `experiments.driver`'s results, the summary records how the action changed within trials:
`recomputed` (a continuing [A] re-selected another action, SPEC 4.8) against `dont_match` (the
set dropped because members stopped matching: [C] empty, or the roulette picked [D]); the paper
reports 68% recomputed. `<out>/trajectory.png` draws one greedy trial of each of the first four
seeds' final populations (`trajectory_steps` in the summary: their lengths, seed by seed).
The readings and ablations of `experiments.common.READINGS` are options here too (e.g.
`--membranes reset`: fresh membranes at every evaluation; `both` runs each option side by side,
the others' configurations named by suffix, e.g. snn-memreset with trajectory-snn-memreset.png).
`--net mlp` (or `both`) runs the sigmoid MLP version with the same settings as a baseline (the
paper runs only the spiking one here; its config is "mlp", its picture trajectory-mlp.png).
`--reference K` also runs a hand-written reactive rule for K trials (`reference_action`: forward,
turning away from the side whose IR reads above 0.05) as a yardstick for the learnt formations,
a waypoint policy that reads the true pose and steers round the box (`waypoint_action`: not
a policy the learner could express, but a floor for the formations and periods the task needs),
and the reactive rule with a turn for 10 actions after each bump (`policy="bump-turn"`: what
answering a bump is worth; the learner sees a bump only as the new [M] it forms), saved as
`reference`, `waypoint` and `bump_turn` (`reference_reports`). `reference_report` also has two
floors a learner should beat, "forward" (forward only) and "random-set" (a random action held
for each set); with `--reverse-turn` below 1 the forward-only robot reaches the goal by itself.
"""

from __future__ import annotations

import functools
import sys

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.khepera import CONTROL_PERIOD, KheperaParams, plot_arena, sensors
from envs.khepera.env import BUMP_HOLD, FORWARD, LEFT, RIGHT
from experiments import driver
from experiments.common import (
    add_phi_option,
    add_reading_options,
    experiment_parser,
    reading_variants,
    require_at_least,
    write_json,
)
from jaxlcs import paper
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run

ENV = "khepera"
#: `--bump-inputs`, an ablation: the arena with the last bump's bumpers among the inputs.
BUMP_ENV = "khepera-bump-inputs"
PROFILES = {  # no probe start in the arena
    "quick": {
        "N": 300,
        "trials": 6,
        "seeds": 1,
        "max_hidden": 8,
        # The paper's cap: at 1500 periods almost no trial reaches the goal (4 of 207 at N = 1000),
        # so the reward is never seen; at 10000 about three in four do.
        "max_steps": 10000,
        "probes": False,
    },
    "paper": {
        "N": 3000,
        "trials": 500,
        "seeds": 10,
        "max_hidden": 16,
        "max_steps": 10000,
        "probes": False,
    },
}
PAPER = paper.KHEPERA
TIMEOUT = 200  # control periods of 64 ms, our reading [A] (the module docstring)


def make_config(
    n: int, max_hidden: int, timeout: int = TIMEOUT, net: str = "snn", **overrides
) -> XCSFConfig:
    """The paper's Khepera learner (SPEC 5.5), spiking or (`net="mlp"`, a baseline the paper does
    not run here) sigmoid MLP with the same birth settings; `overrides` are the readings' and
    ablations' (`experiments.common.READINGS`)."""
    settings = dict(
        net=net,
        N=n,
        max_hidden=max_hidden,
        initial_hidden=6,
        birth_link_p=0.5,
        rate_init_max=(0.02, 0.02, 1.0, 0.02),
        tcs=True,
        phi=0.45,  # [P] Sect. 9 keeps Sect. 8's TCS discount; `--phi` changes it (an ablation)
        rho=0.005,
        timeout=timeout,
    )
    return XCSFConfig(**{**settings, **overrides})


def switch_shares(counters: dict) -> dict:
    """Per seed: action changes by re-selection in a continuing set vs by don't-match drops, over
    all trials and over exploit trials only ("exploit_" keys; the learnt policy's own switches,
    without explore trials' roulette choices)."""
    out = {}
    for prefix in ("", "exploit_"):
        if f"{prefix}action_switches" not in counters:
            continue
        recomputed = np.asarray(counters[f"{prefix}action_switches"], float)
        dont_match = np.asarray(counters[f"{prefix}drop_none_match"], float) + np.asarray(
            counters[f"{prefix}drop_roulette"], float
        )
        total = recomputed + dont_match
        share = np.where(total > 0, recomputed / np.where(total > 0, total, 1), np.nan)
        out[f"{prefix}recomputed"] = recomputed.tolist()
        out[f"{prefix}dont_match"] = dont_match.tolist()
        out[f"{prefix}recomputed_share"] = share.tolist()
    return out


#: The reference policy turns when an IR reading exceeds this: a wall within ~9.5 mm, and the
#: lowest reading a fresh spiking input neuron tells from 0 (0.051, findings: "What a spiking net
#: sees of its input").
REFERENCE_IR = 0.05

#: A bump repeats the previous one when the robot, reversed 10 cm off a wall, drives back into it:
#: within REPEAT_DISTANCE (m) of where that bump left it and REPEAT_ACTIONS actions later (the
#: straight drive back takes about 21).
REPEAT_DISTANCE = 0.15
REPEAT_ACTIONS = 60


def repeats_last_bump(xy, t, last_xy, last_t):
    """Whether a bump that left the robot at `xy` after action `t` repeats the previous one, which
    left it at `last_xy` after action `last_t` (negative: there was none). jnp or numpy."""
    near = jnp.linalg.norm(jnp.asarray(xy) - jnp.asarray(last_xy), axis=-1) < REPEAT_DISTANCE
    return (last_t >= 0) & (t - last_t <= REPEAT_ACTIONS) & near


def reference_action(obs: jax.Array, ir_threshold: float = REFERENCE_IR) -> jax.Array:
    """The reference policy, a hand-written reactive rule (not the paper's): forward until one of
    the learner's IR inputs (obs[..., :3], sensors 0, 2, 5) reads above `ir_threshold`, then turn
    away: left when the right-hand sensor 5 reads the most, right otherwise. It ignores the
    light."""
    ir = obs[..., :3]
    near = jnp.max(ir, axis=-1) > ir_threshold
    turn = jnp.where(ir[..., 2] > jnp.maximum(ir[..., 0], ir[..., 1]), LEFT, RIGHT)
    return jnp.where(near, turn, FORWARD).astype(jnp.int32)


#: The waypoint policy's heading tolerance (rad) before it turns, and its route: round the box
#: by the corner nearer the start (past the box's corners at +-0.4 with the body's radius and a
#: turn's width to spare), then to a point past the goal line.
WAYPOINT_TOLERANCE = 0.15
WAYPOINT_CORNER = 0.75
WAYPOINT_GOAL = (0.9, 0.9)
WAYPOINT_REACHED = 0.1  # m from the corner that counts as passing it
REFERENCE_POLICIES = (
    "reactive", "waypoint", "bump-turn", "bump-turn-random", "forward", "random-set"
)  # fmt: skip
#: The bump-turn policy's turn after a bump, in actions (about 26 deg at the turn's rate).
BUMP_TURN_ACTIONS = 10
#: `reference_reports`: the key each policy is saved under, and what the scripts print for it.
REFERENCE_KEYS = {
    "reference": ("reactive", "reference rule (forward, turn away from IR > {ir:g})"),
    "waypoint": (
        "waypoint",
        "waypoint floor (reads the true pose, round the box: not a sensor policy)",
    ),
    "bump_turn": ("bump-turn", "reference rule plus a turn for {turn} actions after each bump"),
}


def waypoint_corner(pose: jax.Array) -> jax.Array:
    """The corner the waypoint policy passes from a start pose (x, y, yaw): upper-left when the
    start lies nearer the left wall (y > x), lower-right otherwise."""
    c = WAYPOINT_CORNER
    return jnp.where(pose[1] > pose[0], jnp.array([-c, c]), jnp.array([c, -c]))


def waypoint_action(pose: jax.Array, target: jax.Array) -> jax.Array:
    """A floor, not a sensor policy: reads the true pose (x, y, yaw) and steers for `target`,
    turning (left for a target to the left) while the heading is off by more than
    `WAYPOINT_TOLERANCE`, forward otherwise."""
    err = sensors.wrap_angle(jnp.arctan2(target[1] - pose[1], target[0] - pose[0]) - pose[2])
    turn = jnp.where(err > 0, LEFT, RIGHT)
    return jnp.where(jnp.abs(err) > WAYPOINT_TOLERANCE, turn, FORWARD).astype(jnp.int32)


def bump_turn(bumpers: jax.Array) -> jax.Array:
    """The bump-turn policy's turn after a bump, from the bumpers [B1 front-left, B2
    front-right]: left (away) after B2 alone, right otherwise (B1, or both: head-on)."""
    return jnp.where(bumpers[1] & ~bumpers[0], LEFT, RIGHT).astype(jnp.int32)


def bump_turn_random(key: jax.Array) -> jax.Array:
    """The "bump-turn-random" policy's turn after a bump: left or right with equal chance, whichever
    bumper fired (what answering a bump is worth without knowing which side it came from)."""
    return jnp.where(jax.random.bernoulli(key), LEFT, RIGHT).astype(jnp.int32)


def random_action(key: jax.Array) -> jax.Array:
    """The "random-set" policy's action for a new set: forward, right or left with equal chance."""
    return jax.random.randint(key, (), 0, 3).astype(jnp.int32)


@functools.cache
def _reference_trial(timeout: int, ir_threshold: float, policy: str):
    env, _ = envs.make(ENV)
    goal_point = jnp.asarray(WAYPOINT_GOAL)

    def trial(key, params, turn_actions):
        key, k0 = jax.random.split(key)
        obs, state = env.reset(k0, params)
        corner = waypoint_corner(sensors.pose_of(state.data.qpos))

        def body(c):
            obs, state, _, key, periods, bumps, formations, t_i, goal, passed, last, after, held = c
            key, k = jax.random.split(key)
            if policy == "waypoint":
                pose = sensors.pose_of(state.data.qpos)
                passed = passed | (jnp.linalg.norm(pose[:2] - corner) < WAYPOINT_REACHED)
                action = waypoint_action(pose, jnp.where(passed, goal_point, corner))
            elif policy == "forward":
                action = jnp.asarray(FORWARD, jnp.int32)
            else:
                action = reference_action(obs, ir_threshold)
            turns_left, turn = after
            if policy.startswith("bump-turn"):
                action = jnp.where(turns_left > 0, turn, action)
            if policy == "random-set":  # the action drawn at the last formation
                action = held
            if policy == "bump-turn-random":  # its own key: the other policies' draws unchanged
                key, kt = jax.random.split(key)
            obs, state, _, done, info = env.step(k, state, action, params)
            bump = info["bump"]
            if policy.startswith("bump-turn"):
                random_turn = policy == "bump-turn-random"
                next_turn = bump_turn_random(kt) if random_turn else bump_turn(info["bumpers"])
                after = (
                    jnp.where(bump, turn_actions, jnp.maximum(turns_left - 1, 0)),
                    jnp.where(bump, next_turn, turn),
                )
            t_i = t_i + 1
            drop = bump | (t_i >= timeout)
            formations = formations + (drop & ~done)
            if policy == "random-set":  # a new set, a new action: its own key, as above
                key, ka = jax.random.split(key)
                held = jnp.where(drop, random_action(ka), held)
            t_i = jnp.where(drop, 0, t_i)
            t, last_xy, last_t, repeats = last
            xy = info["pose"][:2]
            repeat = bump & repeats_last_bump(xy, t, last_xy, last_t)
            last_xy, last_t = jnp.where(bump, xy, last_xy), jnp.where(bump, t, last_t)
            last = (t + 1, last_xy, last_t, repeats + repeat)
            return (obs, state, done, key, info["steps"], bumps + bump, formations, t_i,
                    info["goal"], passed, last, after, held)  # fmt: skip

        zero = jnp.asarray(0)
        false = jnp.asarray(False)
        # Actions so far, the last bump's (x, y) and action (-1: none yet), repeated bumps.
        last = (zero, jnp.zeros(2), jnp.asarray(-1), zero)
        # bump-turn: actions still to turn, and which way; random-set: the action held.
        after = (zero, jnp.asarray(LEFT))
        held = random_action(jax.random.fold_in(key, 1)) if policy == "random-set" else zero
        init = (obs, state, false, key, zero, zero, jnp.asarray(1), zero, false, false, last, after,
                held)  # fmt: skip
        c = jax.lax.while_loop(lambda c: ~c[2], body, init)
        return {"periods": c[4], "bumps": c[5], "formations": c[6], "goal": c[8],
                "repeats": c[10][3]}  # fmt: skip

    return jax.jit(trial)


def reference_report(
    params: KheperaParams,
    n_trials: int,
    timeout: int = TIMEOUT,
    ir_threshold=REFERENCE_IR,
    policy: str = "reactive",
    turn_actions: int = BUMP_TURN_ACTIONS,
) -> dict:
    """A hand-written policy over n_trials fresh starts (keys 0, 1, ...): per trial its control
    periods (reverses included, the env's `steps`), bumps, [M] formations as the learner would
    count them (one at the start, one after each bump and after every `timeout` actions since the
    last, as the learner's sets time out), the bumps that repeat the previous one
    (`repeats_last_bump`) and whether it reached the goal; their means, and the share of all bumps
    that repeat.
    `policy` "reactive" is `reference_action` on the learner's inputs; "waypoint" is
    `waypoint_action` on the true pose, round the box by `waypoint_corner`: not a policy the
    learner could express, but a floor for the formations and periods the task needs;
    "bump-turn" is `reference_action` except for the `turn_actions` actions after each bump
    (default `BUMP_TURN_ACTIONS`), when it turns away from the bumper that fired (`bump_turn`);
    "bump-turn-random" turns the same number of actions, left or right at random
    (`bump_turn_random`). Two floors a learner should beat: "forward" drives forward only (every
    turn is then the reverse's, with `KheperaParams.reverse_turn` < 1), and "random-set" draws
    an action at each formation and holds it until the set drops (`random_action`), as a TCS
    population that knows nothing would.
    The bumpers are not among the learner's inputs; what a learner sees of a bump is the new [M]
    it forms, whose set could turn for a while as this one does. So it measures what answering a
    bump is worth."""
    if policy not in REFERENCE_POLICIES:
        raise ValueError(f"policy must be one of {REFERENCE_POLICIES}, got {policy!r}")
    require_at_least("turn_actions", turn_actions, 1)
    reads_ir = policy != "waypoint"  # the waypoint policy reads no IR: one compile for any
    trial = _reference_trial(int(timeout), float(ir_threshold) if reads_ir else 0.0, policy)
    turns = jnp.asarray(int(turn_actions))  # traced: one compile for every length
    rows = [jax.device_get(trial(jax.random.PRNGKey(k), params, turns)) for k in range(n_trials)]
    keys = ("periods", "bumps", "formations", "goal", "repeats")
    out = {k: [r[k].item() for r in rows] for k in keys}
    for k in keys:
        out[f"mean_{k}"] = float(np.mean(out[k]))
    bumps = sum(out["bumps"])
    out["repeat_share"] = sum(out["repeats"]) / bumps if bumps else float("nan")
    out.update(trials=n_trials, timeout=int(timeout), policy=policy)
    out["ir_threshold"] = float(ir_threshold) if reads_ir else None
    out["turn_actions"] = int(turn_actions) if policy.startswith("bump-turn") else None
    return out


def reference_reports(params: KheperaParams, n_trials: int, timeout: int, ir_threshold) -> dict:
    """Every `REFERENCE_KEYS` policy's `reference_report` over the same starts, by key; what
    `--reference K` here and in `experiments.analysis.khepera_policy` runs and saves."""
    return {
        key: reference_report(params, n_trials, timeout, ir_threshold, policy)
        for key, (policy, _) in REFERENCE_KEYS.items()
    }


def reference_lines(reports: dict) -> list[str]:
    """One printed line per `reference_reports` entry: what the policy is, then its means."""
    lines = []
    for key, r in reports.items():
        what = REFERENCE_KEYS[key][1].format(ir=r["ir_threshold"], turn=r.get("turn_actions"))
        lines.append(f"{what}, {reference_text(r)}")
    return lines


def pct_text(v) -> str:
    """A share as a whole percentage, "n/a" for None or NaN (no bumps, say)."""
    return "n/a" if v is None or not np.isfinite(v) else f"{v:.0%}"


def reference_text(r: dict) -> str:
    """One line of a `reference_report`'s means, as `main` and `experiments.analysis.khepera_policy`
    print them."""
    return (
        f"{r['trials']} trials: {r['mean_formations']:.1f} [M] formations, "
        f"{r['mean_bumps']:.1f} bumps ({pct_text(r.get('repeat_share'))} repeating the last), "
        f"{r['mean_periods']:.0f} control periods, "
        f"{r['mean_goal']:.0%} to the goal"
    )


TRAJECTORY_SEEDS = 4  # seeds whose greedy trial trajectory.png draws (readable up to ~4 lines)


def _position(before, after, out):
    """The robot's (x, y) before each step (`Run.play`)."""
    return before.env_state.data.qpos[:2]


def greedy_trajectory(run: Run, seed_index: int = 0, key: int = 0) -> np.ndarray:
    """(x, y) of the robot over one exploit trial of a seed's current population, [T, 2]
    (`Run.play`: greedy actions on a copy of the seed's state, from a fresh start)."""
    return run.play(_position, seed_index, key)


def report_extras(config_name: str, entry: dict) -> None:
    """Print the share of action changes made by re-selection (the paper's 68%)."""
    for prefix, trials in (("", "all trials"), ("exploit_", "exploit trials")):
        shares = [
            v
            for v in entry.get("switches", {}).get(f"{prefix}recomputed_share", [])
            if np.isfinite(v)
        ]
        print(
            f"{config_name}: action changes by re-selection, {trials}: "
            + (f"{np.mean(shares):.0%} of switches (paper: 68%)" if shares else "none recorded")
        )


def trajectory_file(config_name: str) -> str:
    """The greedy-trajectory picture of a configuration: trajectory.png for the paper's ("snn"),
    trajectory-<name>.png for the MLP's and for a reading's or ablation's."""
    return "trajectory.png" if config_name == "snn" else f"trajectory-{config_name}.png"


def periods_for(seconds: float, control_period: float) -> int:
    """The whole number of control periods (at least 1) nearest a duration in seconds."""
    return max(1, round(seconds / control_period))


def parser():
    ap = experiment_parser(__doc__, "the quick profile", "N=3000, 500 trials", population=True)
    ap.add_argument(
        "--control-period",
        type=float,
        default=CONTROL_PERIOD,
        dest="control_period",
        help=f"seconds per action (default {CONTROL_PERIOD:g}, SPEC 5.5 [A]; a whole multiple of "
        "the 8 ms physics step); the timeout, trial cap and reverse cap keep their lengths in "
        "seconds unless --timeout / --max-steps give them in periods",
    )
    ap.add_argument(
        "--timeout",
        type=int,
        help=f"TCS timeout, control periods (default {TIMEOUT} at {CONTROL_PERIOD:g} s)",
    )
    ap.add_argument("--max-steps", type=int, dest="max_steps", help="trial cap, control periods")
    ap.add_argument(
        "--bumper-half-width",
        type=float,
        default=KheperaParams.bumper_half_width,
        dest="bumper_half_width",
        help="degrees each bumper covers either side of its +-45 deg mount (default "
        f"{KheperaParams.bumper_half_width:g}: the front half; SPEC 5.5 [A]; others are an "
        "ablation)",
    )
    ap.add_argument(
        "--reverse-turn",
        type=float,
        default=KheperaParams.reverse_turn,
        dest="reverse_turn",
        help="share of v_max the wheel on the fired bumper's side reverses at (default "
        f"{KheperaParams.reverse_turn:g}: straight back, the paper's; below 1 the reverse turns "
        "the robot away from that bumper, an ablation; 0.75 turns it about 30 deg; configs named "
        "<net>-reverse-turn<value>)",
    )
    ap.add_argument(
        "--bump-inputs",
        action="store_true",
        dest="bump_inputs",
        help="an ablation, not the paper's task: the bumpers of the last bump join the six "
        f"inputs for {BUMP_HOLD} observations (env {BUMP_ENV}; configs named <net>-bump-inputs)",
    )
    ap.add_argument(
        "--net",
        choices=["snn", "mlp", "both"],
        default="snn",
        help="spiking (the paper's), MLP (a baseline with the same settings) or both",
    )
    add_reading_options(ap, tcs=True)
    add_phi_option(ap)
    ap.add_argument(
        "--reference",
        type=int,
        default=0,
        help="also run the hand-written reference policy (`reference_action`), the waypoint "
        "floor (`waypoint_action`) and the reference with a turn after each bump for this many "
        "trials each (default 0: skip) and record their periods, bumps, [M] formations and goal "
        "shares",
    )
    return ap


def make_specs(args) -> list[driver.Spec]:
    """The run a parsed command line asks for: the paper's settings with its changes, counts in
    control periods of `--control-period` seconds."""
    _, profile = driver.profile_of(args, PROFILES)
    cp = args.control_period
    if not (np.isfinite(cp) and cp > 0):
        raise ValueError(f"--control-period must be a number of seconds > 0, got {cp}")
    default = KheperaParams()
    params = KheperaParams(
        control_period=cp,
        max_steps=periods_for(profile["max_steps"] * CONTROL_PERIOD, cp)
        if args.max_steps is None
        else args.max_steps,
        reverse_max_steps=periods_for(default.reverse_max_steps * CONTROL_PERIOD, cp),
        bumper_half_width=args.bumper_half_width,
        reverse_turn=args.reverse_turn,
    )
    params.validate()  # a bad flag fails here, naming its field, before any run
    timeout = periods_for(TIMEOUT * CONTROL_PERIOD, cp) if args.timeout is None else args.timeout
    n, h = args.N or profile["N"], args.max_hidden or profile["max_hidden"]
    nets = ["snn", "mlp"] if args.net == "both" else [args.net]
    env, tag = (BUMP_ENV, "-bump-inputs") if args.bump_inputs else (ENV, "")
    if args.reverse_turn != default.reverse_turn:
        tag += f"-reverse-turn{args.reverse_turn:g}"
    return [
        driver.Spec(net + tag + suffix, env, make_config(n, h, timeout, net, **kw), params)
        for net in nets
        for suffix, kw in reading_variants(args, net)
    ]


def main(argv: list[str] | None = None) -> dict:
    args = parser().parse_args(argv)
    require_at_least("--reference", args.reference, 0)  # before the run, not after it
    name, _ = driver.profile_of(args, PROFILES)
    specs = make_specs(args)
    names = [s.name for s in specs]
    summary = driver.run_profile("khepera", args, PROFILES, specs, names, PAPER)
    out = driver.results_folder("khepera", args, name)
    refs = {}
    if args.reference:
        params, timeout = specs[0].env_params, specs[0].config.timeout
        refs = reference_reports(params, args.reference, timeout, REFERENCE_IR)
        print("\n".join(reference_lines(refs)))
    for config_name in names:
        entry = summary["configs"][config_name]
        entry["switches"] = switch_shares(entry["counters"])
        report_extras(config_name, entry)
        entry.update(refs)  # the same env and timeout for every configuration
        final_ckpt = out / f"{config_name}.final.ckpt"
        if final_ckpt.exists():
            run = Run.load(final_ckpt)
            seeds = range(min(TRAJECTORY_SEEDS, len(run.seeds)))
            paths = [greedy_trajectory(run, i) for i in seeds]
            labels = [f"seed {run.seeds[i]}" for i in seeds]
            picture = out / trajectory_file(config_name)
            plot_arena(paths, path=picture, params=specs[0].env_params, labels=labels)
            entry["trajectory_steps"] = [len(xy) for xy in paths]
            lengths = ", ".join(f"{k} {len(xy)}" for k, xy in zip(labels, paths, strict=True))
            print(f"{config_name}: greedy trajectories, control periods: {lengths}; picture: "
                  f"{picture}")  # fmt: skip
    write_json(out / "summary.json", summary)
    return summary


if __name__ == "__main__":
    main(sys.argv[1:])
