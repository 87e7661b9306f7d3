"""glibc malloc settings for the step loop's buffers (Linux only; `tune`).

XLA:CPU allocates a program's temporary buffers at every execution and frees them after it.
glibc serves large allocations with fresh `mmap`s (and gives the top of its heap back to the
system once over 128 kB is free), so every `Run.advance` call at N = 20000 page-faults its
megabytes of temporaries in again: about 2 ms of a call's 3 ms (one SNN step, one seed, AMD
EPYC; docs/benchmarks.md). Serving them from the heap and keeping it removes that cost; memory
that a run has used stays with the process until it exits. Nothing computed changes.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys

# mallopt parameters (glibc malloc.h)
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3
# The largest mmap threshold glibc accepts on 64-bit systems (HEAP_MAX_SIZE / 2).
MMAP_THRESHOLD = 32 * 1024 * 1024
TRIM_THRESHOLD = 2**31 - 1
TOP_PAD = 64 * 1024 * 1024

_done: list[bool] = []


def tune() -> bool:
    """Set glibc's mmap threshold to its maximum and stop it trimming the heap, once per process.
    Returns whether the settings were applied: False off Linux/glibc, or when the environment
    sets JAXLCS_MALLOC_TUNING=0 or any of glibc's own MALLOC_*_ variables (they win)."""
    if _done:
        return _done[0]
    _done.append(_apply())
    return _done[0]


def _apply() -> bool:
    if not sys.platform.startswith("linux") or os.environ.get("JAXLCS_MALLOC_TUNING") == "0":
        return False
    own = ("MALLOC_MMAP_THRESHOLD_", "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_")
    if any(v in os.environ for v in own):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    settings = (
        (_M_MMAP_THRESHOLD, MMAP_THRESHOLD),
        (_M_TRIM_THRESHOLD, TRIM_THRESHOLD),
        (_M_TOP_PAD, TOP_PAD),
    )
    return all(mallopt(param, value) == 1 for param, value in settings)
