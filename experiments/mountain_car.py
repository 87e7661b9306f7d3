"""Spiking TCS on mountain car (paper Sect. 8.3).

    python -m experiments.mountain_car --quick
    python -m experiments.mountain_car --paper   # N = 1000, 5000 trials, 10 seeds

phi 0.45 (`--phi` changes it, an ablation), rho 0.005, timeout 200; inputs scaled to [0, 1];
actions decoded as (H,H) forward,
(L,L) backward, mixed no push (SPEC 2.6, 5.4). There is no probe start here, so no time to
stability: the curves record discrete steps and [M] formations of every exploit trial (the
paper: one [M] per trial from any start within about 100 trials). Results as `experiments.driver`.

After the run, each seed's final population plays `--policy-starts` greedy trials on copies of its
state (`Run.play`, one device call per trial; no learning), and each start is replayed with a
hand-written reference, push in the direction of the velocity (`push_with_velocity`, which
reaches the goal from every start well inside the 200-step timeout, so one [M] per trial is
possible). Per seed the summary's "policy" entry gives both mean step counts, the learner's [M]
formations and single-[M] share, the share of its actions equal to the reference's in the same
state, and its no-push share.

The readings and ablations of `experiments.common.READINGS` are options here too, e.g.
`--snn-input current` (configuration "snn-inputcurrent"): the input values drive the hidden
layer directly, where SPEC 2.4's input neurons give one spike train from fresh membranes for
every velocity in [-0.0385, 0.0281], so a fresh evaluation cannot see the velocity's sign there.
"""

from __future__ import annotations

import functools
import sys

import jax
import jax.numpy as jnp
import numpy as np

import envs
from experiments import driver
from experiments.common import (
    add_phi_option,
    add_reading_options,
    experiment_parser,
    reading_variants,
    require_at_least,
    write_json,
)
from jaxlcs import paper, xcsf
from jaxlcs.config import XCSFConfig
from jaxlcs.runner import Run

ENV = "mountain-car"
PROFILES = {
    "quick": {"N": 300, "trials": 400, "seeds": 2, "max_hidden": 6, "probes": False},
    "paper": {"N": 1000, "trials": 5000, "seeds": 10, "max_hidden": 16, "probes": False},
}
# Sect. 8.3 reports curves, not a table; final structure as read off its figure.
PAPER = paper.MOUNTAIN_CAR
TCS = {"phi": 0.45, "rho": 0.005, "timeout": 200}


def make_config(n: int, max_hidden: int, net: str = "snn", **overrides) -> XCSFConfig:
    return XCSFConfig(net=net, N=n, max_hidden=max_hidden, tcs=True, **{**TCS, **overrides})


PUSH_LEFT, NO_PUSH, PUSH_RIGHT = 0, 1, 2  # the env's actions (envs/mountain_car.py)


def reference_action(velocity):
    """The reference policy's action: push the way the car moves (right when at rest).
    Elementwise on numbers, numpy arrays or traced values (the rollout and the report share it)."""
    return jnp.where(jnp.asarray(velocity) >= 0, PUSH_RIGHT, PUSH_LEFT)


@functools.cache
def _reference_rollout():
    env, _ = envs.make(ENV)

    def run(state, params):
        def body(c):
            st, _, n = c
            a = reference_action(st.velocity)
            _, st, _, done, _ = env.step(jax.random.PRNGKey(0), st, a, params)
            return st, done, n + 1

        init = (state, jnp.asarray(False), jnp.asarray(0, jnp.int32))
        return jax.lax.while_loop(lambda c: ~c[1], body, init)[2]

    return jax.jit(run)


def push_with_velocity(env_state, params=None) -> int:
    """Steps `reference_action` takes from a mountain-car state to the end of the trial (the goal,
    or the env's cap)."""
    params = params if params is not None else envs.make(ENV)[1]
    return int(_reference_rollout()(env_state, params))


def _policy_step(before, after, out):
    """What `policy_report` records of each greedy step (`Run.play`)."""
    return {
        "env_state": before.env_state,
        "action": after.action,  # the action of this step is recorded in the state after it
        "steps": out.steps,
        "formations": out.formations,
    }


def policy_report(run: Run, seed_index: int = 0, n_starts: int = 20) -> dict:
    """The final greedy policy of one seed against `push_with_velocity` from the same starts.

    Each start is one exploit trial (`Run.play`, key k for k < n_starts) on a copy of the state.
    Returns means over the starts: steps and [M] formations of the learner, its share of trials
    in one formation, its share of actions equal to `reference_action` at the state it acted in
    and of no-push actions, and the reference's steps from the same starts."""
    steps, formations, reference, agree, no_push = [], [], [], [], []
    for k in range(n_starts):
        trial = run.play(_policy_step, seed_index, key=k, mode=xcsf.EXPLOIT)
        steps.append(int(trial["steps"][-1]))
        formations.append(int(trial["formations"][-1]))
        start = jax.tree.map(lambda a: a[0], trial["env_state"])
        reference.append(push_with_velocity(start, run.env_params))
        # After the last step the state is the next trial's start, whose action is not this
        # trial's: the last step's action is unseen, so the earlier ones are compared.
        acts = trial["action"][:-1]
        want = np.asarray(reference_action(trial["env_state"].velocity[:-1]))
        if acts.size:
            agree.append(float(np.mean(acts == want)))
            no_push.append(float(np.mean(acts == NO_PUSH)))
    formations = np.array(formations)
    return {
        "starts": n_starts,
        "steps": float(np.mean(steps)),
        "reference_steps": float(np.mean(reference)),
        "goal_share": float(np.mean(np.array(steps) < int(run.env_params.max_steps))),
        "formations": float(formations.mean()),
        "single_formation_share": float(np.mean(formations == 1)),
        "agreement": float(np.mean(agree)) if agree else float("nan"),
        "no_push_share": float(np.mean(no_push)) if no_push else float("nan"),
    }


def main(argv: list[str] | None = None) -> dict:
    ap = experiment_parser(
        __doc__, "the quick profile", "N=1000, 5000 trials, 10 seeds", population=True
    )
    ap.add_argument("--net", choices=["snn", "mlp", "both"], default="snn")
    ap.add_argument(
        "--policy-starts",
        type=int,
        default=20,
        dest="policy_starts",
        help="greedy trials per seed comparing the final policy with push-with-velocity (0: skip)",
    )
    add_reading_options(ap, tcs=True)
    add_phi_option(ap)
    args = ap.parse_args(argv)
    require_at_least("--policy-starts", args.policy_starts, 0)
    name, profile = driver.profile_of(args, PROFILES)
    nets = ["snn", "mlp"] if args.net == "both" else [args.net]
    n, h = args.N or profile["N"], args.max_hidden or profile["max_hidden"]
    specs = [
        driver.Spec(net + suffix, ENV, make_config(n, h, net, **overrides))
        for net in nets
        for suffix, overrides in reading_variants(args, net)
    ]
    names = [s.name for s in specs]
    summary = driver.run_profile("mountain_car", args, PROFILES, specs, names, PAPER)
    out = driver.results_folder("mountain_car", args, name)
    for config_name in names:
        final_ckpt = out / f"{config_name}.final.ckpt"
        if not args.policy_starts or not final_ckpt.exists():
            continue
        run = Run.load(final_ckpt)
        reports = [policy_report(run, i, args.policy_starts) for i in range(len(run.seeds))]
        summary["configs"][config_name]["policy"] = reports
        report_extras(config_name, summary["configs"][config_name])
    write_json(out / "summary.json", summary)
    return summary


def report_extras(config_name: str, entry: dict) -> None:
    """Print the greedy-policy report of each seed, where the entry has one (`policy`)."""
    for seed, r in zip(entry["seeds"], entry.get("policy", ()), strict=False):
        print(
            f"{config_name} seed {seed}, greedy from {r['starts']} starts: "
            f"{r['steps']:.1f} steps (push-with-velocity {r['reference_steps']:.1f}), "
            f"{r['formations']:.2f} [M], "
            f"{r['single_formation_share']:.0%} in one [M], {r['agreement']:.0%} of actions "
            f"as the reference, {r['no_push_share']:.0%} no push"
        )


if __name__ == "__main__":
    main(sys.argv[1:])
