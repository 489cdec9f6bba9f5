"""The dashboard of a running mission, in a real headless Chromium: it lists the mission's actors
(from Ray's state API) and turns a node red once a fault is injected."""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
import urllib.request
from pathlib import Path

import pytest

from tests.test_dashboard import _chromium

pytestmark = pytest.mark.slow
needs_browser = pytest.mark.skipif(
    shutil.which("chromium") is None or shutil.which("chromedriver") is None,
    reason="needs Debian's chromium and chromium-driver (apt-get install chromium chromium-driver)")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _health(port: int) -> dict | None:
    try:
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/health", timeout=2) as r:
            return json.loads(r.read())
    except OSError:
        return None


@needs_browser
def test_live_dashboard_lists_actors_and_shows_the_fault(tmp_path):
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    port = _free_port()
    ray_tmp = tempfile.mkdtemp(prefix="fsa-dash-ray-")
    env = {**os.environ, "RAY_TMPDIR": ray_tmp, "RAY_AUTH_TOKEN_PATH": f"{ray_tmp}/auth_token"}
    cmd = [sys.executable, "-m", "fsactors.cli", "start", "--mission", "skidpad", "--no-record",
           "--quiet", "--dashboard", "--dashboard-port", str(port), "--linger", "20",
           "--fault", "ekf:crash@11", "--out", str(tmp_path / "run")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    browser = None
    try:
        deadline = time.monotonic() + 120
        while _health(port) is None:
            assert proc.poll() is None, proc.stderr.read().decode()[-2000:]
            assert time.monotonic() < deadline, "dashboard never came up"
            time.sleep(0.5)
        browser = _chromium(tmp_path)
        browser.get(f"http://127.0.0.1:{port}/")
        wait = WebDriverWait(browser, 120, poll_frequency=0.2,
                             ignored_exceptions=(StaleElementReferenceException,))
        # lockstep hosts the loop's groups in one actor; the EKF's crash keeps core apart
        hosts = {"core", "gateway+master+sim"}
        wait.until(lambda b: {e.get_attribute("data-actor")
                              for e in b.find_elements(By.CSS_SELECTOR, "[data-actor]")} == hosts)
        # the state API may answer only after the driver's own view (slow start under load);
        # under load a request may also time out (None): ask again
        wait.until(lambda b: ((_health(port) or {}).get("run") or {}).get("actors_source")
                   == "ray_state_api")
        snap = wait.until(lambda b: _health(port))
        assert {a["name"] for a in snap["actors"]} == hosts
        assert {a["computer"] for a in snap["actors"]
                if "gateway" in a["name"].split("+")} == {"incar"}
        wait.until(lambda b: "status-ok" in b.find_element(  # green once the heartbeats flow
            By.CSS_SELECTOR, '[data-node="ekf"]').get_attribute("class"))
        table = subprocess.run([sys.executable, "-m", "fsactors.cli", "health", "--address",
                                f"127.0.0.1:{port}"], capture_output=True, text=True, timeout=60)
        assert table.returncode == 0, table.stderr
        assert "ekf" in table.stdout and "gateway" in table.stdout
        # the EKF's actor dies at 11 s in AS Driving: its row turns red, the AS goes to EMERGENCY
        wait.until(lambda b: "status-fail" in b.find_element(
            By.CSS_SELECTOR, '[data-node="ekf"]').get_attribute("class"))
        wait.until(lambda b: "status-fail" in b.find_element(
            By.CSS_SELECTOR, '[data-actor="core"]').get_attribute("class"))
        assert "status-ok" in browser.find_element(
            By.CSS_SELECTOR, '[data-node="can_gateway"]').get_attribute("class")
        wait.until(lambda b: b.find_element(By.ID, "as-state").text == "AS EMERGENCY")
    finally:
        if browser is not None:
            browser.quit()
        proc.terminate()
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_a_killed_run_leaves_a_readable_recording(tmp_path):
    """SIGKILL the whole run mid-mission: run.mcap still reads, in order, up to the kill."""
    import signal

    import psutil

    from fsactors.recording.recorder import ReadStats
    from fsactors.recording.replay_io import read_raw

    ray_tmp = tempfile.mkdtemp(prefix="fsa-kill-ray-")
    # the killed run cleans up nothing: its ipc sockets go in the temp dir removed below too
    env = {**os.environ, "RAY_TMPDIR": ray_tmp, "RAY_AUTH_TOKEN_PATH": f"{ray_tmp}/auth_token",
           "FSACTORS_IPC_DIR": ray_tmp}
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "fsactors.cli", "start", "--mission", "skidpad",
                             "--quiet", "--out", str(out)], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    family: list[psutil.Process] = []
    try:
        deadline = time.monotonic() + 120
        mcap = out / "run.mcap"
        while not mcap.is_file() or mcap.stat().st_size < 1_000_000:  # zstd: ~2 s of the run
            assert proc.poll() is None and time.monotonic() < deadline
            time.sleep(0.2)
        family = psutil.Process(proc.pid).children(recursive=True)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        for p in family:  # the run's own Ray processes, started by the killed CLI
            try:
                p.kill()
            except psutil.NoSuchProcess:
                pass
        shutil.rmtree(ray_tmp, ignore_errors=True)
    stats = ReadStats()
    msgs = list(read_raw(out / "run.mcap", stats=stats))
    assert len(msgs) > 1000 and stats.bad == 0
    by_topic: dict[str, list[float]] = {}
    for topic, t, _ in msgs:
        by_topic.setdefault(topic, []).append(t)
    assert all(ts == sorted(ts) for ts in by_topic.values())  # each topic in step order
    assert {"sim/imu", "ekf/state", "master/as_status"} <= {topic for topic, _, _ in msgs}
