"""Recording benchmark: what the MCAP recorder costs.

1. µs per ``Recorder.write`` for each message kind (Foxglove conversion + raw pickle + its
   share of the chunk's compression and writing; no flush per write, as in a run), median of
   repeated writes.
2. CPU seconds to record a synthetic pipeline stream (100 Hz VehicleState, 30 Hz ConeMap of
   150 cones, 10 Hz GnssFix, 30 Hz 1280x720 StereoFrame → JPEG), as a fraction of the stream's
   duration (1.0 would mean one core spent entirely on recording), and the file size; the same
   without the camera frames (the modelled-perception pipeline has none).
3. ``--pipeline``: the full simulated skidpad on Ray (``run_mission``, every topic recorded)
   with and without recording, alternated: CPU seconds of this process and all its descendants
   (the Ray actors) per run, sampled every 0.25 s with psutil (an exiting process loses at most
   one sample period), and the extra CPU of recording relative to the run without: the median
   over pairs; also the same for the driver and the host actors only (Ray's daemons, whose CPU
   follows wall time, left out). Ray is started, and one recorded run made, before the first
   measured run. And, measured inside each recorded run, the driver's thread CPU on recording
   against the rest of that run's driver and host CPU, alone and with the hosts' share
   (measured in the hosts by bench/hostprobe/recording_probe.py, which every host attaches: the
   hosts encode what their nodes publish, ``RunInfo.record_mcap``), and how long each host's
   batch of records holds its loop up.
4. ``--wall-loop PERIODS``: one host's records on its two paths, in one run, alternating
   period by period: encoded in the loop (lockstep's path) and handed to the recording's
   encoder thread (the wall clock's), fed what a core host publishes in a record period (0.1 s:
   10 states, 10 commands, 3 cone maps of 150, 1 path, 5 fixes, in turns 10 ms apart): the
   loop's wall time per record period spent on recording (its hooks and the batch's send),
   p50 / p99 / max (ms), and the encoding's thread CPU per period.
5. ``--concurrent PAIRS``: the skidpad with and without recording run at the same time (two
   drivers on one Ray), the CPU of each run's stepping loop (driver thread and host processes,
   start-up and shutdown left out) per simulated second: the machine's speed of the moment is
   the same for both, so the pairs agree within a few per cent where alternated runs swing by
   ±10 %.

    .venv/bin/python bench/recording.py [--json PATH] [--seconds 60] [--pipeline [--pairs 1]]
                                        [--concurrent PAIRS] [--wall-loop PERIODS]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from fsactors import messages as m
from fsactors.recording.recorder import Recorder


def camera_image(rng: np.random.Generator, w: int = 1280, h: int = 720) -> np.ndarray:
    """A road-like BGR frame: sky gradient, textured asphalt, a few coloured cones."""
    img = np.empty((h, w, 3), np.uint8)
    img[: h // 2] = np.linspace(230, 160, h // 2)[:, None, None].astype(np.uint8)
    asphalt = cv2.GaussianBlur(rng.integers(60, 120, (h - h // 2, w), dtype=np.uint8), (5, 5), 0)
    img[h // 2:] = asphalt[..., None]
    for _ in range(12):
        x, y, s = int(rng.integers(0, w)), int(rng.integers(h // 2, h)), int(rng.integers(10, 60))
        col = (255, 80, 20) if rng.random() < 0.5 else (0, 215, 255)
        cv2.fillConvexPoly(img, np.array([[x, y - 2 * s], [x - s, y], [x + s, y]]), col)
    return img


def messages(rng: np.random.Generator) -> dict[str, tuple[str, m.Message]]:
    n = 150
    return {
        "VehicleState": ("ekf/state", m.VehicleState(stamp=1.0, trace=(("imu", 0.99),), x=10.0,
                                                     y=5.0, yaw=0.3, v=8.0)),
        "ConeMap(150)": ("mapper/map", m.ConeMap(stamp=1.0, xy=rng.normal(0, 30, (n, 2)),
                                                 color=rng.integers(0, 4, n), ids=np.arange(n),
                                                 n_obs=np.ones(n, int), visible=np.ones(n, bool))),
        "Path(100)": ("planner/path", m.Path(stamp=1.0, xy=rng.normal(0, 30, (100, 2)),
                                             speed=np.ones(100), curvature=np.zeros(100))),
        "GnssFix": ("gnss/fix", m.GnssFix(stamp=1.0, lat_deg=48.1, lon_deg=11.5,
                                          fix=m.FixType.RTK_FIXED, h_acc_m=0.02)),
        "Heartbeat (JSON)": ("ekf/heartbeat", m.Heartbeat(stamp=1.0, node="ekf", seq=3,
                                                           input_age_s=(("imu", 0.01),))),
        "StereoFrame 1280x720": ("camera/frame", m.StereoFrame(stamp=1.0, left=camera_image(rng))),
    }


def per_message_us(tmp: Path, n: int) -> dict[str, float]:
    out = {}
    rng = np.random.default_rng(0)
    with Recorder(tmp / "per_msg.mcap") as rec:
        for kind, (topic, msg) in messages(rng).items():
            reps = max(5, n // 20) if "Stereo" in kind else n
            times = []
            for k in range(reps):
                t0 = time.perf_counter()
                rec.write(topic, msg, 1.0 + k * 1e-3, flush=False)
                times.append(time.perf_counter() - t0)
            out[kind] = 1e6 * float(np.median(times))
    return out


def stream(tmp: Path, seconds: float, camera: bool = True) -> dict[str, float]:
    rng = np.random.default_rng(1)
    frames = [camera_image(rng) for _ in range(4)]
    base = messages(rng)
    rates = {"ekf/state": 100, "mapper/map": 30, "gnss/fix": 10, "camera/frame": 30}
    if not camera:
        del rates["camera/frame"]
    events = sorted((k / hz, topic) for topic, hz in rates.items() for k in range(int(seconds * hz)))
    path = tmp / "stream.mcap"
    proto = {t: msg for t, msg in base.values()}
    c0, w0 = time.process_time(), time.perf_counter()
    with Recorder(path) as rec:
        for i, (t, topic) in enumerate(events):
            if topic == "camera/frame":
                msg = m.StereoFrame(stamp=t, left=frames[i % len(frames)])
            elif topic == "ekf/state":
                msg = m.VehicleState(stamp=t, x=t, y=0.1 * t, yaw=0.01 * t, v=8.0)
            else:
                msg = proto[topic]
            rec.write(topic, msg, t, flush=False)
            rec.on_drained(idle=False)  # the driver's flushes: once per FLUSH_PERIOD_S
    cpu, wall = time.process_time() - c0, time.perf_counter() - w0
    return {"stream_s": seconds, "messages": len(events), "cpu_s": cpu, "wall_s": wall,
            "cpu_fraction": cpu / seconds, "file_mb": path.stat().st_size / 1e6,
            "mb_per_s": path.stat().st_size / 1e6 / seconds}


class _LoopHost:
    """What a HostRecording uses of its host (run, graph, clock, outlets): the sends kept."""

    def __init__(self, graph, clock: str):
        from fsactors.runtime.run_info import RunInfo

        self.graph, self.group, self.now, self.sent = graph, "core", 0.0, 0
        self.run = RunInfo(run_id="bench", ipc_dir="", clock=clock, step_s=0.01,
                           record_period_s=0.1, record_first_id=1001)
        self.out = self

    def send(self, to: str, frames: list[bytes]) -> None:
        self.sent += 1


def wall_loop(periods: int) -> dict[str, Any]:
    """The loop's time per record period on recording, encoded in it or on the encoder thread
    (see the module docstring), the two alternating period by period."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.recording.host_records import HostRecording

    rng = np.random.default_rng(2)
    base = {t: msg for t, msg in messages(rng).values()}
    graph, _ = build_graph(RunOptions(mission="skidpad", clock="wall"))
    recs = {path: HostRecording(_LoopHost(graph, clock))
            for path, clock in (("in the loop", "lockstep"), ("encoder thread", "wall"))}
    cpu = {path: 0.0 for path in recs}
    for path, rec in recs.items():
        def timed(items, inner=rec._encode, path=path):
            c0 = time.thread_time()
            try:
                return inner(items)
            finally:
                cpu[path] += time.thread_time() - c0
        rec._encode = timed
        if rec.encoder_thread is not None:
            rec.encoder_thread._encode = timed
    loop_ms: dict[str, list[float]] = {path: [] for path in recs}
    for k in range(2 * periods):
        path = list(recs)[k % 2]
        rec, spent = recs[path], 0.0
        for turn in range(10):
            t = (k // 2) * 0.1 + turn * 0.01
            rec.host.now = t
            t0 = time.perf_counter()
            rec.on_publish("ekf/state", m.VehicleState(stamp=t, x=t, y=0.0, yaw=0.1, v=8.0), -1,
                           None)
            rec.on_publish("controller/command", m.ControlCommand(stamp=t, steer=0.1), -1, None)
            if turn % 3 == 0:
                rec.on_publish("mapper/map", base["mapper/map"], -1, None)
            if turn % 2 == 0:
                rec.on_publish("gnss/fix", base["gnss/fix"], -1, None)
            if turn == 0:
                rec.on_publish("planner/path", base["planner/path"], -1, None)
            rec.on_step_done(-1, t, {})
            spent += time.perf_counter() - t0
            time.sleep(0.01)  # the loop waits for its next turn: the thread's time to encode
        loop_ms[path].append(1e3 * spent)
    for rec in recs.values():
        rec.send()
    out: dict[str, Any] = {"periods": periods}
    for path, v in loop_ms.items():
        a = np.asarray(v[1:])  # (the first period builds the channels)
        out[path] = {"loop_ms_p50": round(float(np.percentile(a, 50)), 3),
                     "loop_ms_p99": round(float(np.percentile(a, 99)), 3),
                     "loop_ms_max": round(float(a.max()), 3),
                     "encode_cpu_ms_per_period": round(1e3 * cpu[path] / (periods + 1), 3),
                     "batches_sent": recs[path].host.sent}
    return out


class TreeCpu:
    """CPU seconds (user + system) of this process and its descendants, sampled in a thread, in
    total and by part: ``driver`` (this process), ``actors`` (Ray workers: the host actors that
    run the nodes) and ``ray`` (Ray's own daemons: raylet, GCS, agents)."""

    def __init__(self, period_s: float = 0.25):
        import psutil

        self.root, self.period_s = psutil.Process(), period_s
        self.last: dict[int, float] = {}
        self.part: dict[int, str] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)

    def _kind(self, p) -> str:
        if p.pid == self.root.pid:
            return "driver"
        try:
            title = " ".join(p.cmdline()[:1]) or p.name()
        except Exception:  # noqa: BLE001 - gone
            return "ray"
        return "actors" if title.startswith("ray::") else "ray"

    def _sample(self) -> None:
        for p in [self.root, *self.root.children(recursive=True)]:
            try:
                t = p.cpu_times()
                self.last[p.pid] = t.user + t.system
                if p.pid not in self.part or self.part[p.pid] == "ray":
                    self.part[p.pid] = self._kind(p)  # a worker's title is set once it runs
            except Exception:  # noqa: BLE001 - gone between listing and reading
                pass

    def _loop(self) -> None:
        while not self._stop.wait(self.period_s):
            self._sample()

    def __enter__(self) -> "TreeCpu":
        self._sample()
        self.start = dict(self.last)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self._sample()

    @property
    def cpu_s(self) -> float:
        return sum(v - self.start.get(pid, 0.0) for pid, v in self.last.items())

    def cpu_s_of(self, *parts: str) -> float:
        return sum(v - self.start.get(pid, 0.0) for pid, v in self.last.items()
                   if self.part.get(pid) in parts)


class DriverRecordingCpu:
    """CPU seconds of the driver's thread spent on what only recording makes it do: every
    message of a topic the run would not send it otherwise (camera frames: received,
    unpickled, recorded), appending the hosts' records, and the recorder's writes, flushes and
    close. Measured inside the run (thread CPU time around ``Driver.on_data``,
    ``Recorder.append``, ``Recorder.write``, ``Recorder.flush`` and ``Recorder.close``, the
    outermost call only), so it is read against the same run's total and the machine's speed
    of the moment cancels out."""

    def __init__(self) -> None:
        from fsactors.app.mission_run import MONITORED
        from fsactors.runtime.driver import Driver
        from fsactors.recording.recorder import Recorder

        self.cpu_s, self._depth, watched = 0.0, 0, frozenset(t.encode() for t in MONITORED)
        self._patches = [(Driver, "on_data"), (Recorder, "append"), (Recorder, "write"),
                         (Recorder, "flush"), (Recorder, "close")]
        self._saved = [getattr(cls, name) for cls, name in self._patches]
        acc = self

        def timed(fn, counts=None):
            def wrapper(obj, *a, **kw):
                if acc._depth or (counts is not None and not counts(*a)):
                    return fn(obj, *a, **kw)
                acc._depth, t = 1, time.thread_time()
                try:
                    return fn(obj, *a, **kw)
                finally:
                    acc.cpu_s += time.thread_time() - t
                    acc._depth = 0
            return wrapper

        for (cls, name), fn in zip(self._patches, self._saved):
            setattr(cls, name, timed(fn, (lambda topic_b, *_: topic_b not in watched)
                                     if name == "on_data" else None))

    def close(self) -> None:
        for (cls, name), fn in zip(self._patches, self._saved):
            setattr(cls, name, fn)


def pipeline(tmp: Path, pairs: int) -> dict[str, float]:
    """Skidpad on Ray without and with recording, alternated, after one unmeasured warm-up run:
    CPU s per simulated s of each run, and the extra CPU of recording per pair (its median
    is the figure: single runs on a shared VM vary by ±10 %). Also, within each recorded run,
    the driver's CPU on recording (:class:`DriverRecordingCpu`) against the rest of that run's
    CPU, alone and with the hosts' share (encoding, sending and thinning what only the recorder
    takes: bench/hostprobe/recording_probe.py)."""
    from fsactors.app.mission_run import RunOptions, run_mission
    from fsactors.runtime.ray_host import init_ray

    probe = tmp / "hostprobe"  # the hosts' share (bench/hostprobe/recording_probe.py)
    probe.mkdir()
    os.environ.update(  # the Ray workers started below inherit these
        FSACTORS_RECORDING_PROBE=str(probe), FSACTORS_HOST_HOOKS="recording_probe:attach",
        PYTHONPATH=os.pathsep.join(p for p in (str(Path(__file__).parent / "hostprobe"),
                                               os.environ.get("PYTHONPATH")) if p))
    init_ray()  # Ray's start-up CPU stays out of the first run's figure
    run_mission(RunOptions(mission="skidpad", out=tmp / "warmup", record=True))
    runs: dict[bool, list[dict[str, float]]] = {False: [], True: []}
    for k in range(pairs):
        for record in (False, True):
            rec_cpu = DriverRecordingCpu() if record else None
            try:
                with TreeCpu() as cpu:
                    r = run_mission(RunOptions(mission="skidpad", out=tmp / f"p{k}{record}",
                                               record=record))
            finally:
                if rec_cpu is not None:
                    rec_cpu.close()
            assert r["completed"], r
            size = (tmp / f"p{k}{record}" / "run.mcap").stat().st_size if record else 0
            sim = r["sim_time_s"]
            runs[record].append({"cpu_s": cpu.cpu_s, "sim_s": sim, "wall_s": r["wall_time_s"],
                                 "mcap_mb": size / 1e6, "cpu_s_per_sim_s": cpu.cpu_s / sim,
                                 "pipeline_cpu_s_per_sim_s": cpu.cpu_s_of("driver", "actors") / sim,
                                 "driver_cpu_s": cpu.cpu_s_of("driver"),
                                 "actors_cpu_s": cpu.cpu_s_of("actors"),
                                 "ray_daemons_cpu_s": cpu.cpu_s_of("ray")})
            reports = [json.loads(f.read_text()) for f in probe.iterdir()]
            hosts_rec = [r["recording_cpu_s"] for r in reports]
            batch_ms = {r["group"]: r["batch_ms"] for r in reports}
            for f in probe.iterdir():
                f.unlink()
            if rec_cpu is not None:
                if not hosts_rec:
                    raise RuntimeError("no host wrote its probe report (bench/hostprobe)")
                rest = cpu.cpu_s_of("driver", "actors") - rec_cpu.cpu_s
                both = rec_cpu.cpu_s + sum(hosts_rec)
                runs[record][-1].update(
                    driver_recording_cpu_s=rec_cpu.cpu_s, driver_recording_fraction=rec_cpu.cpu_s / rest,
                    hosts_recording_cpu_s=sum(hosts_rec), hosts_reporting=len(hosts_rec),
                    batch_ms_p50_p99_max={g: [round(float(np.percentile(v, q)), 2)
                                              for q in (50, 99, 100)] if v else None
                                          for g, v in sorted(batch_ms.items())},
                    recording_fraction=both / (cpu.cpu_s_of("driver", "actors") - both))

    def extra(key: str) -> tuple[float, list[float], float, float]:
        a, b = ([x[key] for x in runs[rec]] for rec in (False, True))
        ratios = [y / x - 1.0 for x, y in zip(a, b)]
        return float(np.median(ratios)), [round(v, 4) for v in ratios], float(np.median(a)), \
            float(np.median(b))

    within = [x["driver_recording_fraction"] for x in runs[True]]
    full = [x["recording_fraction"] for x in runs[True]]
    tree, tree_pairs, tree_plain, tree_rec = extra("cpu_s_per_sim_s")
    pipe, pipe_pairs, pipe_plain, pipe_rec = extra("pipeline_cpu_s_per_sim_s")
    return {"pairs": pairs, "cpu_s_per_sim_s_plain": tree_plain,
            "cpu_s_per_sim_s_recording": tree_rec, "extra_cpu_fraction": tree,
            "extra_cpu_fraction_per_pair": tree_pairs,
            "pipeline_cpu_s_per_sim_s_plain": pipe_plain,
            "pipeline_cpu_s_per_sim_s_recording": pipe_rec,
            "pipeline_extra_cpu_fraction": pipe, "pipeline_extra_cpu_fraction_per_pair": pipe_pairs,
            "driver_recording_fraction": float(np.median(within)),
            "driver_recording_fraction_per_run": [round(v, 4) for v in within],
            "recording_fraction": float(np.median(full)),
            "recording_fraction_per_run": [round(v, 4) for v in full],
            "hosts_recording_cpu_s_per_sim_s": float(np.median(
                [x["hosts_recording_cpu_s"] / x["sim_s"] for x in runs[True]])),
            "driver_recording_cpu_s_per_sim_s": float(np.median(
                [x["driver_recording_cpu_s"] / x["sim_s"] for x in runs[True]])),
            "batch_ms_p50_p99_max": runs[True][-1]["batch_ms_p50_p99_max"],
            "mcap_mb": runs[True][-1]["mcap_mb"], "runs": {str(k): v for k, v in runs.items()}}


class LoopCpu:
    """CPU seconds of each run's stepping loop (``Driver.run_lockstep``): its driver thread and
    its host processes (all their threads), from the first step to the last, start-up and
    shutdown left out; keyed by run id with the simulated seconds and whether it recorded."""

    def __init__(self) -> None:
        import psutil

        from fsactors.runtime.driver import Driver

        self.runs: dict[str, tuple[float, float, bool]] = {}
        self._orig = orig = Driver.run_lockstep
        acc = self

        def cpu(procs) -> float:
            return time.thread_time() + sum(sum(p.cpu_times()[:2]) for p in procs)

        def run_lockstep(drv, *a, **kw):
            procs = [psutil.Process(h.info["pid"]) for h in drv.hosts.values()]
            c0, s0 = cpu(procs), drv.step
            try:
                return orig(drv, *a, **kw)
            finally:
                acc.runs[drv.run.run_id] = (cpu(procs) - c0, (drv.step - s0) * drv.run.step_s,
                                            drv.on_drained is not None)
        Driver.run_lockstep = run_lockstep

    def close(self) -> None:
        from fsactors.runtime.driver import Driver

        Driver.run_lockstep = self._orig


def concurrent(tmp: Path, pairs: int) -> dict[str, object]:
    """Skidpad on Ray without and with recording at the same time (two drivers, one Ray), so
    the VM's speed of the moment is the same for both: extra CPU of the recorded run's stepping
    loop (driver thread and hosts; :class:`LoopCpu`) per simulated second, per pair; the median
    is the figure. Both compete for the same 2 cores, and the recorded one runs alone for its
    last seconds (it is slower), which favours it a little; the drivers' shared zmq I/O thread
    is in neither."""
    from fsactors.app.mission_run import RunOptions, run_mission
    from fsactors.runtime.ray_host import init_ray

    init_ray()
    loop = LoopCpu()
    ratios, rows = [], []
    try:
        for k in range(pairs):
            got: dict[bool, dict] = {}

            def go(record: bool) -> None:
                got[record] = run_mission(RunOptions(mission="skidpad", record=record,
                                                     out=tmp / f"c{k}{record}"))
            threads = [threading.Thread(target=go, args=(rec,)) for rec in (False, True)]
            for t in threads:
                t.start()
            for t in threads:
                t.join()
            assert got[False]["completed"] and got[True]["completed"], got
            per = {rec: cpu / sim for cpu, sim, rec in loop.runs.values()}
            loop.runs.clear()
            ratios.append(per[True] / per[False] - 1.0)
            rows.append({"plain_cpu_s_per_sim_s": per[False], "recording_cpu_s_per_sim_s": per[True]})
    finally:
        loop.close()
    return {"pairs": pairs, "extra_cpu_fraction": float(np.median(ratios)),
            "extra_cpu_fraction_per_pair": [round(r, 4) for r in ratios], "runs": rows}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--n", type=int, default=400, help="writes per kind for the µs figures")
    ap.add_argument("--pipeline", action="store_true", help="also the full skidpad on Ray")
    ap.add_argument("--pairs", type=int, default=1, help="pipeline: runs with/without")
    ap.add_argument("--wall-loop", type=int, default=0, metavar="PERIODS",
                    help="also a host's records encoded in its loop vs on its encoder thread")
    ap.add_argument("--concurrent", type=int, default=0, metavar="PAIRS",
                    help="also PAIRS of skidpads with and without recording run at once")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory(prefix="fsa-bench-rec-") as d:
        per = per_message_us(Path(d), args.n)
        st = stream(Path(d), args.seconds)
        st_nocam = stream(Path(d), args.seconds, camera=False)
        pipe = pipeline(Path(d), args.pairs) if args.pipeline else None
        conc = concurrent(Path(d), args.concurrent) if args.concurrent else None
        loop = wall_loop(args.wall_loop) if args.wall_loop else None
    print(f"{'message kind':<24}{'µs / write':>12}")
    for kind, us in per.items():
        print(f"{kind:<24}{us:>12.1f}")
    print(f"\nstream {st['stream_s']:.0f} s, {st['messages']} messages: cpu {st['cpu_s']:.2f} s "
          f"(= {100 * st['cpu_fraction']:.1f} % of one core), wall {st['wall_s']:.2f} s, "
          f"file {st['file_mb']:.1f} MB ({st['mb_per_s']:.2f} MB/s)")
    print(f"without camera frames: {100 * st_nocam['cpu_fraction']:.1f} % of one core, "
          f"{st_nocam['mb_per_s']:.2f} MB/s")
    if pipe is not None:
        print(f"skidpad on Ray: {pipe['cpu_s_per_sim_s_plain']:.3f} CPU s per simulated s without "
              f"recording, {pipe['cpu_s_per_sim_s_recording']:.3f} with: "
              f"{100 * pipe['extra_cpu_fraction']:+.1f} % CPU (median of {pipe['pairs']} pairs: "
              f"{', '.join(f'{100 * x:+.1f}' for x in pipe['extra_cpu_fraction_per_pair'])}); "
              f"run.mcap {pipe['mcap_mb']:.0f} MB")
        print(f"driver and host actors only (Ray's daemons left out): "
              f"{pipe['pipeline_cpu_s_per_sim_s_plain']:.3f} without, "
              f"{pipe['pipeline_cpu_s_per_sim_s_recording']:.3f} with: "
              f"{100 * pipe['pipeline_extra_cpu_fraction']:+.1f} % (pairs: "
              f"{', '.join(f'{100 * x:+.1f}' for x in pipe['pipeline_extra_cpu_fraction_per_pair'])})")
        print(f"within each recorded run, the driver's CPU on recording against the rest of the "
              f"run (driver and hosts): {100 * pipe['driver_recording_fraction']:.1f} % (runs: "
              f"{', '.join(f'{100 * x:.1f}' for x in pipe['driver_recording_fraction_per_run'])})")
        print(f"and with the hosts' share (bench/hostprobe: "
              f"{1e3 * pipe['hosts_recording_cpu_s_per_sim_s']:.1f} ms per simulated s, driver "
              f"{1e3 * pipe['driver_recording_cpu_s_per_sim_s']:.1f}): "
              f"{100 * pipe['recording_fraction']:.1f} % (runs: "
              f"{', '.join(f'{100 * x:.1f}' for x in pipe['recording_fraction_per_run'])})")
        print("each host's batch of records holds its loop up for (wall ms, p50 / p99 / max): "
              + "; ".join(f"{g} {'/'.join(map(str, v))}" for g, v in
                          pipe["batch_ms_p50_p99_max"].items() if v))
    if conc is not None:
        print(f"run at once, the recorded run's stepping loop against the plain one's: "
              f"{100 * conc['extra_cpu_fraction']:+.1f} % CPU (median of {conc['pairs']} pairs: "
              f"{', '.join(f'{100 * x:+.1f}' for x in conc['extra_cpu_fraction_per_pair'])})")
    if loop is not None:
        print(f"a host's loop per record period on recording ({loop['periods']} periods each, "
              "alternating):")
        print("| path | loop ms p50 | p99 | max | encoding CPU ms per period | batches |")
        print("|---|---|---|---|---|---|")
        for path in ("in the loop", "encoder thread"):
            r = loop[path]
            print(f"| {path} | {r['loop_ms_p50']} | {r['loop_ms_p99']} | {r['loop_ms_max']} | "
                  f"{r['encode_cpu_ms_per_period']} | {r['batches_sent']} |")
    if args.json:
        args.json.write_text(json.dumps({"us_per_write": per, "stream": st,
                                         "stream_no_camera": st_nocam, "pipeline": pipe,
                                         "concurrent": conc, "wall_loop": loop,
                                         "loadavg": os.getloadavg()}, indent=2))


if __name__ == "__main__":
    main()
