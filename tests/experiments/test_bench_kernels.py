"""The profile breakdown of `experiments.bench.kernels --profile`."""

import jax
import jax.numpy as jnp

from experiments.bench import kernels


def _event(name, ts, dur, tid=1):
    return {"ph": "X", "name": name, "ts": ts, "dur": dur, "pid": 1, "tid": tid}


def test_self_times_subtract_nested_operations_per_thread():
    events = [
        _event("ThunkExecutor::Execute", 0, 100),  # the runtime's event: not an operation
        _event("while.1", 0, 100),
        _event("fusion.a", 10, 20),
        _event("fusion.b", 40, 30),
        _event("fusion.c", 45, 5),  # nested in fusion.b
        _event("fusion.a", 80, 10),
        _event("$python frame", 0, 500),
        _event("fusion.a", 0, 7, tid=2),  # another thread: not nested in while.1
        {"ph": "i", "name": "fusion.a", "ts": 1, "pid": 1, "tid": 1},  # instant: ignored
    ]
    times = kernels.op_self_times(events)
    assert times == {
        "while.1": (100 - 20 - 30 - 10, 1),
        "fusion.a": (20 + 10 + 7, 3),
        "fusion.b": (30 - 5, 1),
        "fusion.c": (5, 1),
    }


def test_profile_of_a_jitted_function_lists_its_operations():
    def f(x):
        return jax.lax.fori_loop(0, 20, lambda i, a: jnp.sin(a) * 1.5 + i, x)

    rows = kernels.profile_ops(jax.jit(f), (jnp.ones(50_000),), calls=3, top=2)
    assert 1 <= len(rows) <= 3
    assert all(r["ms_per_call"] >= 0 and r["launches_per_call"] > 0 for r in rows)
    assert abs(sum(r["share"] for r in rows) - 1.0) < 1e-9
    # The loop body runs 20 times per call: some operation is launched at least that often.
    assert max(r["launches_per_call"] for r in rows) >= 20
