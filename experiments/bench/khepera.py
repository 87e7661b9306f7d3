"""Benchmark of the MJX Khepera arena (SPEC 9.1): world steps per second, next to C MuJoCo.

Measures, in one run on this machine:
- C MuJoCo: a plain `mujoco.mj_step` loop on the same MJCF and timestep, wheels at full speed.
- The env, one world and vmapped over 8 and 64: `lax.scan` over T control steps of the jitted
  `env.step` (physics substeps + bumper checks + 8 IR rays + 8 light sensors), so the figure is
  throughput without per-call dispatch. Robots drive forward in open space (no bumps), so every
  control step is exactly `substeps` physics steps.
- Latency: the wall time of one jitted `env.step` call for one world (one control step, sensors
  included), dispatch included, as a learner stepping from Python would see it.

Compile times are reported too. Usage: `python -m experiments.bench.khepera [--quick]`.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from envs.khepera import FORWARD, KheperaEnv
from experiments.common import format_table, machine_info, write_json

PROFILES = {
    "quick": {"batches": (1, 8), "control_steps": 20, "c_seconds": 2.0, "latency_calls": 50},
    "full": {"batches": (1, 8, 64), "control_steps": 40, "c_seconds": 5.0, "latency_calls": 200},
}


def open_space_poses(n: int) -> jnp.ndarray:
    """Host side: n start poses [n, 3] in the south-west corridor, heading east, >= 0.3 m clear."""
    y = np.linspace(-0.9, -0.6, n) if n > 1 else np.array([-0.75])
    return jnp.asarray(np.stack([np.full(n, -0.9), y, np.zeros(n)], axis=1), jnp.float32)


def bench_c(env: KheperaEnv, seconds: float) -> dict:
    """Host side: C MuJoCo physics steps per second on the env's own model, wheels at v_max."""
    model = env.mj_model
    data = mujoco.MjData(model)
    data.qpos[:2] = [-0.9, -0.75]
    mujoco.mj_forward(model, data)
    data.ctrl[:] = env.default_params.v_max
    n = int(seconds / model.opt.timestep)
    start = time.perf_counter()
    for _ in range(n):
        mujoco.mj_step(model, data)
    wall = time.perf_counter() - start
    return {"substeps_per_s": n / wall, "control_steps_per_s": n / wall / env.substeps}


def bench_env(env: KheperaEnv, batch: int, control_steps: int) -> dict:
    """Host side: time `scan(vmap(env.step))` over control_steps on device, after compiling it."""
    params = env.default_params
    step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    @jax.jit
    def rollout(state, keys):
        def one(state, key):
            _, state, _, _, info = step(key, state, jnp.full(batch, FORWARD), params)
            return state, (info["periods"], info["bump"])

        return jax.lax.scan(one, state, keys)

    state = jax.jit(jax.vmap(env.state_at))(open_space_poses(batch))
    keys = jax.random.split(jax.random.PRNGKey(0), (control_steps, batch))
    start = time.perf_counter()
    compiled = rollout.lower(state, keys).compile()
    compile_s = time.perf_counter() - start
    jax.block_until_ready(compiled(state, keys))  # warm-up run
    start = time.perf_counter()
    _, (periods, bumps) = jax.block_until_ready(compiled(state, keys))
    wall = time.perf_counter() - start
    world_steps = int(np.asarray(periods).sum())
    return {
        "batch": batch,
        "compile_s": compile_s,
        "control_steps_per_s": world_steps / wall,
        "substeps_per_s": world_steps * env.substeps / wall,
        "bumps": int(np.asarray(bumps).sum()),
    }


def bench_latency(env: KheperaEnv, calls: int) -> dict:
    """Wall time of one jitted `env.step` call for one world, dispatch included."""
    step = jax.jit(env.step)
    state = env.state_at(open_space_poses(1)[0])
    key = jax.random.PRNGKey(1)
    action = jnp.asarray(FORWARD, jnp.int32)
    start = time.perf_counter()
    _, state, *_ = jax.block_until_ready(step(key, state, action, env.default_params))
    compile_s = time.perf_counter() - start
    _, state, *_ = jax.block_until_ready(step(key, state, action, env.default_params))
    times = []
    for _ in range(calls):
        start = time.perf_counter()
        _, state, *_ = jax.block_until_ready(step(key, state, action, env.default_params))
        times.append(time.perf_counter() - start)
    return {
        "compile_s": compile_s,
        "median_ms": 1e3 * float(np.median(times)),
        "p90_ms": 1e3 * float(np.percentile(times, 90)),
    }


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="batches 1 and 8, shorter runs")
    ap.add_argument("--substeps", type=int, default=None, help="physics steps per 64 ms action")
    ap.add_argument("--out", type=Path, default=Path("results") / "bench_khepera.json")
    args = ap.parse_args(argv)
    profile = PROFILES["quick" if args.quick else "full"]
    env = KheperaEnv() if args.substeps is None else KheperaEnv(substeps=args.substeps)
    machine = machine_info()
    machine["mujoco"] = mujoco.__version__
    print(
        f"machine: {machine['cpu']}, {machine['cores']} cores; jax {machine['jax']}, "
        f"mujoco {machine['mujoco']}"
    )
    print(f"command: {machine['command']}")
    print(f"timestep {env.mj_model.opt.timestep * 1e3:g} ms x {env.substeps} substeps = 64 ms")

    c = bench_c(env, profile["c_seconds"])
    runs = [bench_env(env, b, profile["control_steps"]) for b in profile["batches"]]
    latency = bench_latency(env, profile["latency_calls"])

    rows = [
        ["C mj_step, 1 world", f"{c['substeps_per_s']:.0f}", f"{c['control_steps_per_s']:.0f}", "-"]
    ]
    rows += [
        [
            f"MJX env.step, {r['batch']} world(s)",
            f"{r['substeps_per_s']:.0f}",
            f"{r['control_steps_per_s']:.0f}",
            f"{r['compile_s']:.1f}",
        ]
        for r in runs
    ]
    print(format_table(["world steps/s", "physics substeps", "control steps", "compile s"], rows))
    print(
        f"one control step incl. sensors, 1 world, per jitted call: median "
        f"{latency['median_ms']:.2f} ms, p90 {latency['p90_ms']:.2f} ms "
        f"(compile {latency['compile_s']:.1f} s)"
    )
    result = {
        "machine": machine,
        "substeps": env.substeps,
        "timestep_s": env.mj_model.opt.timestep,
        "c_mujoco": c,
        "env": runs,
        "latency": latency,
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_json(args.out, result)
    print(f"saved {args.out}")
    return result


if __name__ == "__main__":
    main()
