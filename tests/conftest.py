"""Shared fixtures: one local Ray cluster for the whole session, in its own temp dir."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DATA = Path(__file__).resolve().parent / "data"


@pytest.fixture(scope="session")
def ray_cluster():
    """A local Ray node (both ``onboard`` and ``incar`` resources), started once per session."""
    import ray

    from fsactors.runtime.ray_host import init_ray, prepare_ray_env

    tmp = tempfile.mkdtemp(prefix="fsa-test-ray-")
    os.environ["RAY_TMPDIR"] = tmp
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(Path(tmp) / "auth_token")
    prepare_ray_env(tmp)
    init_ray(num_cpus=2)
    yield ray
    ray.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)


@pytest.fixture
def data_dir() -> Path:
    return DATA
