"""Session setup for the test suite.

Many tests compile the same step kernels (the same config, seeds and environment), and pytest-xdist
spreads them over worker processes that would each compile them again. A persistent JAX
compilation cache, shared by every worker and by the subprocesses some tests start, lets a later
compilation of the same program load the executable instead. The cache key covers the program,
the compile options, the jax version and the backend, so a changed kernel compiles afresh; a read
that fails (an entry another worker is still writing) falls back to compiling. It lives in
`.pytest_cache/jax` (ignored by git) and persists between local runs; CI starts from an empty one.
Nothing evicts old entries (about 28 MB for one suite run), so delete the folder now and then.
`JAXLCS_TEST_COMPILATION_CACHE=0` turns it off, and a `JAX_COMPILATION_CACHE_DIR` already set wins.

Most of the suite's time is compilation, so the tests compile with most of XLA's optimisations off
(`JAX_DISABLE_MOST_OPTIMIZATIONS=1`, inherited by the subprocesses): a fresh clone's suite took
9 min 48 s against 14 min 33 s with them on (2-core AMD EPYC). What a program computes is the same
up to float rounding, and the tests compare runs with runs, so they check the same things. The one
exception is the native LIF kernel, which reproduces the optimised XLA kernel bit for bit (its
fused multiply-adds): `tests/jaxlcs/test_native.py` turns the optimisations back on for its own
tests. `JAX_DISABLE_MOST_OPTIMIZATIONS=0 python -m pytest` runs everything as users run it.
"""

from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("JAX_DISABLE_MOST_OPTIMIZATIONS", "1")

_CACHE = os.environ.get("JAXLCS_TEST_COMPILATION_CACHE", "1") != "0"
if _CACHE:
    _DIR = os.environ.setdefault(
        "JAX_COMPILATION_CACHE_DIR", str(Path(__file__).parents[1] / ".pytest_cache" / "jax")
    )
    # Kernels that compile in under half a second are not worth a disk round trip.
    os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")

import gc  # noqa: E402

import jax  # noqa: E402 - after the environment, which jax reads when it loads its config
import pytest  # noqa: E402

if _CACHE:
    jax.config.update("jax_compilation_cache_dir", _DIR)
    jax.config.update(
        "jax_persistent_cache_min_compile_time_secs",
        float(os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"]),
    )


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program after each test module.

    Each XLA:CPU executable keeps its own memory mappings, and a pytest-xdist worker that
    compiles a few hundred of them crosses Linux's default limit of 65530 mappings per process
    (`vm.max_map_count`); the next compile then dies with a segmentation fault inside XLA. At
    360 tests on 2 workers three suite runs of four crashed so in `tests/jaxlcs/test_tcs.py`,
    and the one that passed had a worker at 58786 mappings. A module's programs are not
    reused by the next module (the persistent cache above brings back any that are, cheaply),
    so clearing the caches between modules bounds the mappings without changing any result.
    """
    yield
    jax.clear_caches()
    gc.collect()


def _module_own(baseid: str, module: str) -> bool:
    """A fixture defined in the module itself or in a conftest of its folder below tests/ (not
    this conftest's, which every module has)."""
    return baseid == module or (baseid not in ("", "tests") and module.startswith(baseid + "/"))


def pytest_collection_modifyitems(config, items):
    """Keep the tests that share a module-scoped fixture of their own module on one worker.

    Under pytest-xdist's default `load` distribution a module's tests spread over the workers, and
    each worker sets up the module's fixture again: the two tiny grid runs of `test_compare.py`
    (about 30 s) or the three of `test_merge.py` ran once per worker. With `--dist loadgroup`
    (pyproject's addopts; without `-n` it does nothing) an `xdist_group` mark named after the
    module sends all its tests to one worker, so the fixture is set up once; every other test is
    distributed as before. A module-scoped fixture of a folder's conftest (tests/experiments/)
    counts as the module's; this conftest's own autouse fixture does not.
    """
    for item in items:
        module = item.nodeid.split("::")[0]
        info = getattr(item, "_fixtureinfo", None)
        defs = [] if info is None else [d for ds in info.name2fixturedefs.values() for d in ds]
        if any(d.scope == "module" and _module_own(d.baseid, module) for d in defs):
            item.add_marker(pytest.mark.xdist_group(module))
