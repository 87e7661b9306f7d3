"""jaxlcs._malloc: glibc malloc settings, applied once, skippable, never an error."""

import os
import subprocess
import sys

import pytest

CHILD = """
from jaxlcs import _malloc
print(_malloc.tune(), _malloc.tune())
"""


def _run(env_extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith("MALLOC_")}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    return out.stdout.split()


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc settings, Linux only")
def test_tune_applies_once_and_reports_it():
    assert _run({}) == ["True", "True"]


def test_tune_is_skipped_when_asked_or_when_glibc_is_set_by_hand():
    assert _run({"JAXLCS_MALLOC_TUNING": "0"}) == ["False", "False"]
    assert _run({"MALLOC_TRIM_THRESHOLD_": "1000000"}) == ["False", "False"]
