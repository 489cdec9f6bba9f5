"""The package runs on Python 3.10 (the Jetson's JetPack 6 interpreter): a static check with
vermin, since no 3.10 interpreter is at hand. It flags 3.11+ names (tomllib, typing.Self,
enum.StrEnum, datetime.UTC, ExceptionGroup, except*, ...) in the package, benchmarks
and tests."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
MIN = "3.10"

pytest.importorskip("vermin")


def test_requires_python_is_the_checked_minimum():
    text = (ROOT / "pyproject.toml").read_text()  # no tomllib: it is 3.11's
    assert re.findall(r'^requires-python = "(.*)"$', text, re.M) == [f">={MIN}"]


def test_package_needs_no_newer_python_than_the_minimum():
    out = subprocess.run(
        [sys.executable, "-c", "import sys, vermin; sys.exit(vermin.main())",
         f"-t={MIN}-", "--violations", "--no-tips", "--eval-annotations", "--backport",
         "typing", "-p=1", str(ROOT / "fsactors"), str(ROOT / "bench"), str(ROOT / "tests")],
        capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
