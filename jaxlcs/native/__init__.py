"""Native CPU kernels through the XLA FFI: the LIF population kernel of `jaxlcs.snn.evaluate` and
the set update of `jaxlcs.xcsf.update_set`.

`lif.cc` beside this file computes what `snn._evaluate_population` computes, with the same float32
operations in the same order, so its results are equal bit for bit
(`tests/jaxlcs/test_native.py`); the XLA kernel spends its time moving weights into tiles and
launching ~15000 small operations per call (`experiments/bench/kernels.py --profile`), the native
one walks the classifiers once. `sets.cc` computes `update_set` for the set's members only, where
XLA's elementwise code computes it for every row and keeps the old values outside the set (two
`pow` passes over the population per step). No build step at install: the first use compiles
both sources into one library with the system C++ compiler (``$CXX``, else ``c++``) against
`jax.ffi.include_dir()` into a cache folder (``$JAXLCS_CACHE_DIR``, else ``~/.cache/jaxlcs``),
keyed by the sources, the flags, the jaxlib version and the CPU, and later processes load it
from there.

`XCSFConfig.snn_kernel` and `XCSFConfig.update_kernel` pick the kernels: "auto" (the default)
uses the native one where it builds and the backend is the CPU, else the XLA kernel (with one
warning saying why); "native" requires it and raises if it cannot be had; "xla" never uses it.
Since the results are the same, the choice changes speed only. The equality is a property of
these sources and of the XLA CPU code they mirror (which operations XLA fuses into one rounding,
which divisions its simplifier turns into products, measured on jaxlib 0.10): on another jaxlib,
`tests/jaxlcs/test_native.py` is what says whether it still holds.
"""

from __future__ import annotations

import ctypes
import functools
import hashlib
import os
import platform
import shutil
import subprocess
import tempfile
import warnings
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxlcs.config import SNN_KERNELS
from jaxlcs.numerics import reciprocal32

SOURCES = (Path(__file__).with_name("lif.cc"), Path(__file__).with_name("sets.cc"))
TARGET = "jaxlcs_lif"
SET_TARGET = "jaxlcs_set_update"
# -ffp-contract=off: no fused multiply-adds, so every operation rounds as XLA's does.
FLAGS = ("-O3", "-march=native", "-ffp-contract=off", "-std=c++17", "-shared", "-fPIC")


class NativeUnavailable(RuntimeError):
    """The native kernel cannot be built or loaded here (the message says why)."""


def cache_dir() -> Path:
    """Where compiled kernels are kept: $JAXLCS_CACHE_DIR, else ~/.cache/jaxlcs."""
    env = os.environ.get("JAXLCS_CACHE_DIR")
    return Path(env) if env else Path.home() / ".cache" / "jaxlcs"


def _cpu_id() -> str:
    """The CPU's model and flags (a library built with -march=native runs on this CPU only)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or platform.machine()
    keep = [ln for ln in text.splitlines() if ln.startswith(("model name", "flags"))]
    return "\n".join(sorted(set(keep))) or platform.machine()


def library_path(compiler: str) -> Path:
    """The cached library's path for this source, compiler, flags, jaxlib and CPU."""
    key = hashlib.sha256()
    for src in SOURCES:
        key.update(src.read_bytes())
    for part in (compiler.encode(), " ".join(FLAGS).encode()):
        key.update(part)
    key.update(jax.__version__.encode() + jax.ffi.include_dir().encode() + _cpu_id().encode())
    return cache_dir() / f"lif-{key.hexdigest()[:16]}.so"


def build() -> Path:
    """Compile `lif.cc` and `sets.cc` into the cache (once; concurrent builders each write a
    temporary file and rename it into place) and return the library's path. Raises
    NativeUnavailable."""
    if not hasattr(jax, "ffi"):
        raise NativeUnavailable(f"jax {jax.__version__} has no jax.ffi (jax >= 0.4.31 has)")
    compiler = os.environ.get("CXX", "c++")
    if shutil.which(compiler) is None:
        raise NativeUnavailable(f"no C++ compiler {compiler!r} on PATH (set $CXX)")
    out = library_path(compiler)
    if out.exists():
        return out
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
        os.close(fd)
    except OSError as e:
        raise NativeUnavailable(f"cache folder {out.parent} is not writable: {e}") from e
    cmd = [compiler, *FLAGS, "-I", jax.ffi.include_dir(), *map(str, SOURCES), "-o", tmp]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
        if res.returncode != 0:
            raise NativeUnavailable(f"{' '.join(cmd)} failed:\n{res.stderr[-2000:]}")
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return out


@functools.cache
def _load() -> Path:
    path = build()
    try:
        lib = ctypes.cdll.LoadLibrary(str(path))
        handler, set_handler = lib.JaxlcsLif, lib.JaxlcsSetUpdate
    except (OSError, AttributeError) as e:
        raise NativeUnavailable(f"cannot load {path}: {e}") from e
    jax.ffi.register_ffi_target(TARGET, jax.ffi.pycapsule(handler), platform="cpu")
    jax.ffi.register_ffi_target(SET_TARGET, jax.ffi.pycapsule(set_handler), platform="cpu")
    return path


def ensure() -> Path:
    """Build and register the kernel (once per process); raises NativeUnavailable."""
    if jax.default_backend() != "cpu":
        raise NativeUnavailable(
            f"the native kernel runs on the CPU; the backend is {jax.default_backend()!r}"
        )
    return _load()


@functools.cache
def _auto() -> bool:
    try:
        ensure()
    except NativeUnavailable as e:
        warnings.warn(f"jaxlcs: the XLA kernels are used ({e})", RuntimeWarning, stacklevel=3)
        return False
    return True


def use_native(choice: str, field: str = "snn_kernel") -> bool:
    """Resolve a kernel choice (`XCSFConfig.snn_kernel` or `update_kernel`, named by `field`:
    "auto", "native", "xla") to whether the native kernel runs; "native" raises
    NativeUnavailable where it cannot be built or loaded."""
    if choice == "xla":
        return False
    if choice == "native":
        ensure()
        return True
    if choice == "auto":
        return _auto()
    raise ValueError(f"{field} must be one of {SNN_KERNELS}, got {choice!r}")


def lif_population(net, x, state, params):
    """`snn._evaluate_population` for one population (no seed axis) through the native kernel:
    returns (high [C, O] bool, counts [C, O] int32, the new state, of `state`'s class)."""
    ensure()  # registers the kernel in this process (SNNParams built by hand skip from_config)
    n_classifiers = net.weights.shape[0]
    n_hidden = net.node_alive.shape[-1]
    n_out = net.weights.shape[1] - n_hidden
    consts = jnp.stack([params.a, params.b, params.c, params.mthresh]).astype(jnp.float32)
    out_types = (
        jax.ShapeDtypeStruct((n_classifiers, n_out), jnp.int32),
        jax.ShapeDtypeStruct(state.membrane.shape, jnp.float32),
        jax.ShapeDtypeStruct(state.hidden_spikes.shape, jnp.bool_),
    )
    call = jax.ffi.ffi_call(TARGET, out_types, vmap_method="sequential")
    counts, membrane, spikes = call(
        net.weights.astype(jnp.float32),
        net.enabled.astype(jnp.bool_),
        net.node_alive.astype(jnp.bool_),
        net.node_sign.astype(jnp.float32),
        jnp.asarray(x, jnp.float32),
        state.membrane.astype(jnp.float32),
        state.hidden_spikes.astype(jnp.bool_),
        consts,
        window=np.int64(params.window),
        input_current=np.int64(params.input_current),
        threads=np.int64(params.threads),
    )
    return (
        counts >= params.high_spikes,
        counts,
        state.replace(membrane=membrane, hidden_spikes=spikes),
    )


def set_update(pop, in_set, xt, scale, payoff, config):
    """`xcsf.update_set` for one population (no seed axis) through the native kernel, from its
    x~ = (x0, x) and NLMS scale eta / |x~|^2 as `update_set` computes them: the same Population,
    with exp, pred_w, error, as_size and fitness updated on the set's rows."""
    ensure()
    f32 = jnp.float32
    eps0 = config.eps0_abs
    consts = jnp.stack(
        [
            jnp.asarray(payoff, f32),
            jnp.asarray(scale, f32),
            f32(config.beta),
            f32(1.0 / config.beta),
            f32(config.alpha),
            f32(config.nu),
            f32(eps0),
            f32(reciprocal32(eps0)),
        ]
    )
    fields = ("exp", "pred_w", "error", "as_size", "fitness")
    arrays = [getattr(pop, n).astype(f32) for n in fields]
    call = jax.ffi.ffi_call(
        SET_TARGET,
        tuple(jax.ShapeDtypeStruct(a.shape, f32) for a in arrays),
        vmap_method="sequential",
        input_output_aliases={2 + i: i for i in range(len(fields))},
    )
    out = call(
        jnp.asarray(in_set, jnp.bool_),
        pop.num.astype(jnp.int32),
        *arrays,
        jnp.asarray(xt, f32),
        consts,
        error_before=np.int64(config.error_order == "before_prediction"),
    )
    return pop.replace(**dict(zip(fields, out, strict=True)))
