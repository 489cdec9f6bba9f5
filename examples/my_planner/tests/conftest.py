"""One local Ray cluster for the session, in its own temp dir (as fsactors' own tests do)."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def ray_cluster():
    import ray

    from fsactors.runtime.ray_host import init_ray

    tmp = tempfile.mkdtemp(prefix="my-planner-ray-")
    os.environ["RAY_TMPDIR"] = tmp
    os.environ["RAY_AUTH_TOKEN_PATH"] = str(Path(tmp) / "auth_token")
    init_ray(num_cpus=2)
    yield ray
    ray.shutdown()
    shutil.rmtree(tmp, ignore_errors=True)
