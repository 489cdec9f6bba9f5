"""CAN gateway cost at the 10 ms cadence: CPU (% of one core) of the bus adapter's TX and RX
threads, and the jitter of the AI2VCU_Status frame intervals, on a python-can virtual bus with a
SimVcu answering in the main thread.

    .venv/bin/python bench/can_gateway.py [--seconds 5] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import can
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fsactors.hw.can_gateway import GatewayCore  # noqa: E402
from fsactors.hw.canbus import CanBusAdapter, from_can_message, to_can_message  # noqa: E402
from fsactors.messages import Ami, ControlCommand  # noqa: E402
from fsactors.sim.vcu import SimVcu  # noqa: E402


def _thread_cpu(ident: int) -> float:
    return time.clock_gettime(time.pthread_getcpuclockid(ident))


def run(seconds: float) -> dict[str, float]:
    channel = f"bench_can_gateway_{os.getpid()}"
    peer = can.Bus(interface="virtual", channel=channel)
    core = GatewayCore()
    adapter = CanBusAdapter(core, "virtual", channel)
    vcu = SimVcu()
    vcu.set_mission(Ami.AUTOCROSS)
    vcu.set_asms(True)
    vcu.set_tsms(True)
    adapter.start()
    status_stamps: list[float] = []
    cpu0: dict[str, float] = {}
    t_start = None
    try:
        deadline = time.monotonic()
        warmup_end = deadline + 0.5
        end = warmup_end + seconds
        while True:
            now = time.monotonic()
            if now >= end:
                break
            if t_start is None and now >= warmup_end:
                t_start = now
                cpu0 = {k: _thread_cpu(i) for k, i in adapter.thread_ids().items()}
                status_stamps.clear()
            core.master_alive(now)
            core.set_command(ControlCommand(stamp=now, accel=0.5, target_speed=3.0), now)
            while (m := peer.recv(0)) is not None:
                if m.arbitration_id == 0x510:
                    status_stamps.append(m.timestamp)
                vcu.on_frame(from_can_message(m, now), now)
            for f in vcu.step(now, (0.0, 0.0, 0.0, 0.0), 0.0):
                peer.send(to_can_message(f))
            deadline += 0.01
            time.sleep(max(deadline - time.monotonic(), 0.0))
        elapsed = time.monotonic() - t_start
        cpu = {k: _thread_cpu(i) - cpu0.get(k, 0.0) for k, i in adapter.thread_ids().items()}
    finally:
        adapter.close()
        peer.shutdown()
    intervals_ms = np.diff(np.asarray(status_stamps)) * 1e3
    h = adapter.health()
    return {
        "seconds": round(elapsed, 3),
        "cpu_tx_thread_pct": 100 * cpu.get("tx", 0.0) / elapsed,
        "cpu_rx_thread_pct": 100 * sum(v for k, v in cpu.items() if k != "tx") / elapsed,
        "cpu_total_pct": 100 * sum(cpu.values()) / elapsed,
        "status_frames": int(len(status_stamps)),
        "interval_p50_ms": float(np.percentile(intervals_ms, 50)),
        "interval_p99_ms": float(np.percentile(intervals_ms, 99)),
        "interval_max_ms": float(intervals_ms.max()),
        "tx_frames": h["tx_frames"],
        "send_errors": h["send_errors"],
        "overruns": h["overruns"],
        "vcu_state": vcu.as_state.name,
        "vcu_faults": sorted(vcu.faults),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=5.0)
    ap.add_argument("--json", type=Path, default=None, help="write the figures as JSON")
    args = ap.parse_args()
    res = run(args.seconds)
    print(f"{'figure':<22}{'value':>12}")
    for k, v in res.items():
        print(f"{k:<22}{v:>12.3f}" if isinstance(v, float) else f"{k:<22}{str(v):>12}")
    if args.json:
        args.json.write_text(json.dumps(res, indent=2))


if __name__ == "__main__":
    main()
