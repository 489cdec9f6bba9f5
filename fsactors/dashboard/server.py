"""The health dashboard: a self-contained web page and a JSON API, and the terminal table.

:class:`Dashboard` serves, from its own thread (stdlib ``ThreadingHTTPServer``):

* ``/``: ``dashboard.html`` beside this module (no external resources), which polls
  ``/api/health`` every 500 ms and paints each node and actor red/amber/green;
* ``/api/health``: ``snapshot()`` as JSON (non-finite floats → ``null``). If the snapshot
  provider raises, the answer is HTTP 500 with ``{"error": ...}`` and the page says so.

Snapshot schema (filled by the runtime from Ray's state API and the heartbeats)::

    {"run":     {"mission", "clock", "sim_time_s", "wall_time_s", "laps_total" (optional,
                 drives the progress bar), ...},
     "as":      {"state", "substate", "mission", "lap", "lap_times_s", "speed_mps"},
     "actors":  [{"name", "state": ALIVE|DEAD|RESTARTING|PENDING, "node", "pid", "restarts",
                  "computer": onboard|incar}],
     "nodes":   [{"name", "group", "status": ok|warn|fail, "heartbeat_age_s", "proc_p50_ms",
                  "proc_p99_ms", "input_rates_hz": {input: Hz}, "drops", "errors", "last_error",
                  "rejected", "last_rejected"}],
     "latency": [{"path", "p50_ms", "p99_ms"}],
     "faults":  [{"t", "node", "what"}]}

:func:`format_health_table` renders the same snapshot as a rich renderable for the terminal.
"""

from __future__ import annotations

import json
import logging
import math
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any, Callable

from rich.console import Group
from rich.table import Table
from rich.text import Text

log = logging.getLogger("fsactors.dashboard")
PAGE = Path(__file__).with_name("dashboard.html")
ACTOR_STATUS = {"ALIVE": "ok", "PENDING": "warn", "RESTARTING": "warn", "DEAD": "fail"}
STYLE = {"ok": "green", "warn": "yellow", "fail": "bold red"}


def _clean(v: Any) -> Any:
    """Replace non-finite floats by None so the JSON is standard."""
    if isinstance(v, float):
        return v if math.isfinite(v) else None
    if isinstance(v, dict):
        return {str(k): _clean(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_clean(x) for x in v]
    return v


def snapshot_json(snapshot: dict[str, Any]) -> bytes:
    """The snapshot as standard JSON bytes (unknown objects by ``str``)."""
    return json.dumps(_clean(snapshot), allow_nan=False, default=str).encode()


class Dashboard:
    """HTTP dashboard over ``snapshot`` on ``host:port`` (``port=0``: any free port)."""

    def __init__(self, snapshot: Callable[[], dict[str, Any]], host: str = "127.0.0.1",
                 port: int = 8600):
        self.snapshot = snapshot
        self.host = host
        self.port = port
        self.requests = 0
        self.errors = 0
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}/"

    def _handler(self) -> type[BaseHTTPRequestHandler]:
        dash = self
        page = PAGE.read_bytes()

        class Handler(BaseHTTPRequestHandler):
            def _send(self, code: int, body: bytes, ctype: str) -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.end_headers()
                self.wfile.write(body)

            def do_GET(self) -> None:  # noqa: N802 - http.server API
                dash.requests += 1
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(200, page, "text/html; charset=utf-8")
                elif path == "/api/health":
                    try:
                        body = snapshot_json(dash.snapshot())
                    except Exception as e:  # noqa: BLE001 - report, keep serving
                        dash.errors += 1
                        log.warning("snapshot failed: %s", e)
                        body = json.dumps({"error": f"{type(e).__name__}: {e}"}).encode()
                        self._send(500, body, "application/json")
                        return
                    self._send(200, body, "application/json")
                else:
                    self._send(404, b'{"error": "not found"}', "application/json")

            def log_message(self, fmt: str, *args: Any) -> None:
                log.debug("%s " + fmt, self.address_string(), *args)

        return Handler

    def start(self) -> "Dashboard":
        """Bind and serve in a daemon thread; ``port`` becomes the bound port."""
        if self._server is not None:
            return self
        self._server = ThreadingHTTPServer((self.host, self.port), self._handler())
        self._server.daemon_threads = True
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={
            "poll_interval": 0.1}, name="fsactors-dashboard", daemon=True)
        self._thread.start()
        log.info("dashboard on %s", self.url)
        return self

    def stop(self) -> None:
        """Stop serving and release the port (idempotent)."""
        if self._server is None:
            return
        self._server.shutdown()
        self._server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._server = None
        self._thread = None

    def __enter__(self) -> "Dashboard":
        return self.start()

    def __exit__(self, *exc: Any) -> None:
        self.stop()


# --- terminal ----------------------------------------------------------------------------------


def _fmt(v: Any, spec: str = ".1f") -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec) if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def format_health_table(snapshot: dict[str, Any]) -> Group:
    """The snapshot as rich tables: AS/run header, nodes, actors, latencies, last faults."""
    run, asd = snapshot.get("run", {}), snapshot.get("as", {})
    laps = ", ".join(_fmt(t, ".2f") for t in asd.get("lap_times_s", []) or []) or "-"
    head = Text.assemble(
        ("AS " + str(asd.get("state", "?")), "bold"),
        f"  {asd.get('substate', '')}  mission {asd.get('mission', run.get('mission', '?'))}"
        f"  lap {_fmt(asd.get('lap'), 'd')}  laps [{laps}]"
        f"  v {_fmt(asd.get('speed_mps'), '.1f')} m/s"
        f"  t_sim {_fmt(run.get('sim_time_s'), '.2f')} s  t_wall {_fmt(run.get('wall_time_s'), '.2f')} s")

    nodes = Table(title="nodes", expand=False)
    for col in ("node", "group", "status", "hb age s", "p50 ms", "p99 ms", "inputs Hz",
                "drops", "errors", "rejected", "last error"):
        nodes.add_column(col)
    for n in snapshot.get("nodes", []):
        st = str(n.get("status", "?"))
        rates = " ".join(f"{k}={_fmt(v, '.0f')}" for k, v in (n.get("input_rates_hz") or {}).items())
        nodes.add_row(str(n.get("name", "?")), str(n.get("group", "")), Text(st, STYLE.get(st, "")),
                      _fmt(n.get("heartbeat_age_s"), ".2f"), _fmt(n.get("proc_p50_ms"), ".2f"),
                      _fmt(n.get("proc_p99_ms"), ".2f"), rates, _fmt(n.get("drops"), "d"),
                      _fmt(n.get("errors"), "d"), _fmt(n.get("rejected"), "d"),
                      str(n.get("last_error") or n.get("last_rejected") or ""))

    actors = Table(title="actors")
    for col in ("actor", "state", "computer", "ray node", "pid", "restarts"):
        actors.add_column(col)
    for a in snapshot.get("actors", []):
        st = str(a.get("state", "?"))
        actors.add_row(str(a.get("name", "?")), Text(st, STYLE.get(ACTOR_STATUS.get(st, ""), "")),
                       str(a.get("computer", "")), str(a.get("node", ""))[:12],
                       _fmt(a.get("pid"), "d"), _fmt(a.get("restarts"), "d"))

    parts: list[Any] = [head, nodes, actors]
    if snapshot.get("latency"):
        lat = Table(title="latency")
        for col in ("path", "p50 ms", "p99 ms"):
            lat.add_column(col)
        for row in snapshot["latency"]:
            lat.add_row(str(row.get("path", "")), _fmt(row.get("p50_ms")), _fmt(row.get("p99_ms")))
        parts.append(lat)
    if snapshot.get("faults"):
        ft = Table(title="last faults")
        for col in ("t s", "node", "what"):
            ft.add_column(col)
        for f in snapshot["faults"][-10:]:
            ft.add_row(_fmt(f.get("t"), ".2f"), str(f.get("node", "")), str(f.get("what", "")))
        parts.append(ft)
    return Group(*parts)
