"""Health dashboard: JSON API, terminal table, and the page in a real headless Chromium."""

from __future__ import annotations

import copy
import json
import shutil
import threading
import time
import urllib.error
import urllib.request

import pytest
from rich.console import Console

from fsactors.dashboard.server import Dashboard, format_health_table

SNAPSHOT = {
    "run": {"mission": "trackdrive", "clock": "lockstep", "sim_time_s": 42.5, "wall_time_s": 12.25,
            "laps_total": 10},
    "as": {"state": "DRIVING", "substate": "lap", "mission": "trackdrive", "lap": 3,
           "lap_times_s": [31.42, 29.87], "speed_mps": 7.25},
    "actors": [
        {"name": "perception", "state": "ALIVE", "node": "a1b2c3d4e5f6a7", "pid": 4242,
         "restarts": 0, "computer": "onboard"},
        {"name": "gateway", "state": "ALIVE", "node": "a1b2c3d4e5f6a7", "pid": 4343,
         "restarts": 1, "computer": "incar"},
    ],
    "nodes": [
        {"name": "ekf", "group": "perception", "status": "ok", "heartbeat_age_s": 0.01,
         "proc_p50_ms": 0.41, "proc_p99_ms": 1.9, "input_rates_hz": {"imu": 100.0, "gnss": 10.0},
         "drops": 0, "errors": 0, "last_error": ""},
        {"name": "planner", "group": "perception", "status": "warn", "heartbeat_age_s": 0.2,
         "proc_p50_ms": 3.2, "proc_p99_ms": float("nan"), "input_rates_hz": {"map": 30.0},
         "drops": 4, "errors": 0, "last_error": ""},
        {"name": "can_gateway", "group": "gateway", "status": "ok", "heartbeat_age_s": 0.0,
         "proc_p50_ms": 0.1, "proc_p99_ms": 0.3, "input_rates_hz": {}, "drops": 0, "errors": 0,
         "last_error": ""},
    ],
    "latency": [{"path": "camera→controller", "p50_ms": 38.0, "p99_ms": 61.5}],
    "faults": [{"t": 12.5, "node": "gateway", "what": "restarted #1"}],
}


class FakeProvider:
    """A mutable snapshot, as the runtime would keep it."""

    def __init__(self):
        self.lock = threading.Lock()
        self.snap = copy.deepcopy(SNAPSHOT)
        self.fail = False

    def __call__(self):
        with self.lock:
            if self.fail:
                raise RuntimeError("ray state API unreachable")
            return copy.deepcopy(self.snap)


@pytest.fixture
def served():
    provider = FakeProvider()
    dash = Dashboard(provider, port=0).start()
    yield provider, dash
    dash.stop()


def get(url: str) -> tuple[int, bytes, str]:
    try:
        with urllib.request.urlopen(url, timeout=5) as r:
            return r.status, r.read(), r.headers["Content-Type"]
    except urllib.error.HTTPError as e:
        return e.code, e.read(), e.headers["Content-Type"]


def test_api_serves_the_snapshot_as_standard_json(served):
    provider, dash = served
    assert dash.port > 0
    code, body, ctype = get(dash.url + "api/health")
    assert code == 200 and ctype == "application/json"
    data = json.loads(body)  # strict JSON: NaN became null
    assert data["nodes"][1]["proc_p99_ms"] is None
    assert data["as"]["lap_times_s"] == [31.42, 29.87]
    assert [a["name"] for a in data["actors"]] == ["perception", "gateway"]
    provider.snap["nodes"][0]["status"] = "fail"
    assert json.loads(get(dash.url + "api/health")[1])["nodes"][0]["status"] == "fail"
    provider.fail = True
    code, body, _ = get(dash.url + "api/health")
    assert code == 500 and "unreachable" in json.loads(body)["error"] and dash.errors == 1
    code, body, ctype = get(dash.url)
    assert code == 200 and ctype.startswith("text/html")
    page = body.decode()
    assert "/api/health" in page and "http://" not in page and "https://" not in page  # no CDN
    assert get(dash.url + "nope")[0] == 404


def test_stop_releases_the_port():
    dash = Dashboard(lambda: SNAPSHOT, port=0).start()
    port = dash.port
    dash.stop()
    again = Dashboard(lambda: SNAPSHOT, port=port).start()  # same port binds again
    try:
        assert get(again.url + "api/health")[0] == 200
    finally:
        again.stop()
    dash.stop()  # idempotent


def test_terminal_table_lists_everything():
    console = Console(record=True, width=200, color_system=None)
    console.print(format_health_table(SNAPSHOT))
    out = console.export_text()
    assert "AS DRIVING" in out and "lap 3" in out and "31.42, 29.87" in out and "7.2 m/s" in out
    for name in ("ekf", "planner", "can_gateway", "perception", "gateway", "camera→controller",
                 "restarted #1", "imu=100"):
        assert name in out
    planner = next(line for line in out.splitlines() if "planner" in line)
    assert "warn" in planner and "3.20" in planner and " - " in planner  # NaN p99 shown as -


@pytest.mark.skipif(shutil.which("chromium") is None or shutil.which("chromedriver") is None,
                    reason="needs chromium and chromedriver (apt-get install chromium chromium-driver)")
def test_page_in_headless_chromium_turns_a_failed_node_red(served, tmp_path):
    pytest.importorskip("selenium", reason="needs selenium (pip install selenium)")
    from selenium.common.exceptions import StaleElementReferenceException
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    def read(b, by, sel, what="class"):
        """An attribute (or the text) of an element; the page re-renders every refresh, so an
        element found a moment ago may be gone: look it up again."""
        for _ in range(50):
            try:
                e = b.find_element(by, sel)
                return e.text if what == "text" else e.get_attribute(what)
            except StaleElementReferenceException:
                time.sleep(0.02)
        raise AssertionError(f"{sel} kept going stale")

    provider, dash = served
    browser = _chromium(tmp_path)
    try:
        browser.get(dash.url)
        wait = WebDriverWait(browser, 15, poll_frequency=0.1,
                             ignored_exceptions=(StaleElementReferenceException,))
        wait.until(lambda b: len(b.find_elements(By.CSS_SELECTOR, "[data-actor]")) == 2)
        actors = {a: read(browser, By.CSS_SELECTOR, f'[data-actor="{a}"]')
                  for a in ("perception", "gateway")}
        assert set(actors) == {"perception", "gateway"}
        assert all("status-ok" in c for c in actors.values())
        assert "status-ok" in read(browser, By.CSS_SELECTOR, '[data-node="ekf"]')
        assert "status-warn" in read(browser, By.CSS_SELECTOR, '[data-node="planner"]')
        assert read(browser, By.ID, "as-state", "text") == "AS DRIVING"
        assert "2 of 10 laps" in read(browser, By.ID, "progress-text", "text")
        assert "restarted #1" in read(browser, By.ID, "faults", "text")
        assert "61.5" in read(browser, By.ID, "latency", "text")

        with provider.lock:  # the EKF fails, its actor dies
            provider.snap["nodes"][0].update(status="fail", errors=3, last_error="NaN in covariance")
            provider.snap["actors"][0]["state"] = "DEAD"
            provider.snap["as"]["state"] = "EMERGENCY"
        t0 = time.monotonic()
        wait.until(lambda b: "status-fail" in b.find_element(
            By.CSS_SELECTOR, '[data-node="ekf"]').get_attribute("class"))
        assert time.monotonic() - t0 < 5.0
        assert "NaN in covariance" in read(browser, By.CSS_SELECTOR, '[data-node="ekf"]', "text")
        wait.until(lambda b: "status-fail" in b.find_element(
            By.CSS_SELECTOR, '[data-actor="perception"]').get_attribute("class"))
        assert "status-ok" in read(browser, By.CSS_SELECTOR, '[data-node="can_gateway"]')
        wait.until(lambda b: b.find_element(By.ID, "as-state").text == "AS EMERGENCY")

        provider.fail = True  # provider error: the page says the data is not live
        wait.until(lambda b: "status-fail" in b.find_element(By.ID, "conn").get_attribute("class"))
    finally:
        browser.quit()


def _chromium(tmp_path):
    """Headless Chromium with a fresh profile, no network services of its own."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = shutil.which("chromium")
    for arg in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                "--disable-background-networking", "--disable-component-update", "--disable-sync",
                "--disable-dev-shm-usage", f"--user-data-dir={tmp_path / 'chromium-profile'}"):
        opts.add_argument(arg)
    return webdriver.Chrome(options=opts, service=Service(shutil.which("chromedriver")))
