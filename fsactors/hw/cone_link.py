"""A cone-observation link over UDP on 127.0.0.1: modelled perception for a hardware-in-the-loop
bench whose computer cannot run the camera and detector in real time. The simulator sends each
frame's cones (base_link, m) as one JSON datagram with its age at sending; the receiver stamps
them on its own clock less that age, so the two processes share no clock.

Datagram: ``{"age_s": float, "xy": [[x, y], ...], "color": [int, ...], "cov": [[[a, b], [c, d]],
...]}``. A datagram that does not parse, or whose arrays disagree, is counted and dropped.
"""

from __future__ import annotations

import json
import socket
from dataclasses import dataclass

import numpy as np

MAX_DATAGRAM = 65507


@dataclass(frozen=True)
class LinkCones:
    """One frame's cones: xy (N,2) m, color (N,), cov (N,2,2) m², age (s) when sent."""

    age_s: float
    xy: np.ndarray
    color: np.ndarray
    cov: np.ndarray


def encode(age_s: float, xy: np.ndarray, color: np.ndarray, cov: np.ndarray) -> bytes:
    return json.dumps({"age_s": round(float(age_s), 6), "xy": np.round(xy, 4).tolist(),
                       "color": np.asarray(color, int).tolist(),
                       "cov": np.round(cov, 6).tolist()}).encode()


def decode(data: bytes) -> LinkCones:
    """ValueError for a datagram that is not one frame's cones."""
    try:
        d = json.loads(data)
        age = float(d["age_s"])
        xy = np.asarray(d["xy"], float).reshape(-1, 2)
        color = np.asarray(d["color"], np.int64).reshape(-1)
        cov = np.asarray(d["cov"], float).reshape(-1, 2, 2)
    except (ValueError, TypeError, KeyError) as e:
        raise ValueError(f"not a cone datagram: {type(e).__name__}: {e}") from None
    if not (len(xy) == len(color) == len(cov)) or not (0.0 <= age < 10.0) \
            or not (np.isfinite(xy).all() and np.isfinite(cov).all()):
        raise ValueError("cone datagram: arrays of different lengths or values not finite")
    return LinkCones(age, xy, color, cov)


class ConeLinkSender:
    """Sends to 127.0.0.1:``port`` (nothing listening: the datagrams are lost, as on a bus)."""

    def __init__(self, port: int):
        self.addr = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sent = self.errors = 0

    def send(self, age_s: float, xy: np.ndarray, color: np.ndarray, cov: np.ndarray) -> None:
        try:
            self.sock.sendto(encode(age_s, xy, color, cov), self.addr)
            self.sent += 1
        except OSError:
            self.errors += 1

    def close(self) -> None:
        self.sock.close()


class ConeLinkReceiver:
    """Listens on 127.0.0.1:``port``; :meth:`poll` returns what arrived, never blocking."""

    def __init__(self, port: int):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.received = self.bad = 0
        self.last_error = ""

    def poll(self) -> list[LinkCones]:
        out = []
        while True:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                return out
            try:
                out.append(decode(data))
                self.received += 1
            except ValueError as e:
                self.bad += 1
                self.last_error = str(e)

    def close(self) -> None:
        self.sock.close()
