"""Camera driver: OpenCV capture (device index, video file, side-by-side stereo stream) or the ZED
SDK (:mod:`fsactors.hw.zed`), read on a capture thread into a latest-frame slot.

A ZED over UVC presents itself as one camera whose frames are ``2W x H``: left eye | right eye,
unrectified; give the calibration's distortion/rectification to rectify it here. Through the ZED
SDK the pair arrives rectified with a depth image.

Frames are stamped on the grabber's clock: with the time the grabber reports for the image
(the ZED SDK's exposure time), else when ``grab()`` returned; a consumer on another clock
converts with its own offset.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Literal, Protocol

import cv2
import numpy as np

from fsactors.hw.stereo import Rectifier, StereoCalibration

Layout = Literal["mono", "side_by_side"]


class CameraError(RuntimeError):
    """A camera could not be opened or delivered a malformed frame."""


class CameraUnavailable(CameraError):
    """The requested camera backend is not installed on this machine."""


@dataclass(frozen=True)
class CapturedFrame:
    """One capture: left (HxWx3 uint8 BGR), right (or None for mono), depth (HxW float32 m, NaN
    unknown; only from an SDK), capture time (s, driver clock) and a sequence number."""

    left: np.ndarray
    right: np.ndarray | None
    depth_m: np.ndarray | None
    t_capture: float
    seq: int


Grab = tuple[np.ndarray, np.ndarray | None, np.ndarray | None, float | None]


class Grabber(Protocol):
    """A frame source the driver thread polls. ``grab`` returns (left, right, depth, image time
    on ``clock`` or None) or None when no frame came (end of file if ``is_file``, else a device
    failure)."""

    is_file: bool
    clock: Callable[[], float]

    def open(self) -> None: ...

    def grab(self) -> Grab | None: ...

    def release(self) -> None: ...


def parse_source(source: str | int) -> int | str:
    """A device index (int or all-digit string) or a path/URL (str)."""
    if isinstance(source, int):
        return source
    s = str(source).strip()
    if not s:
        raise CameraError("empty camera source")
    return int(s) if s.isdigit() else s


def split_side_by_side(frame: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split a ``2W x H`` side-by-side frame into (left, right) views (no copy)."""
    if frame.ndim not in (2, 3) or frame.shape[1] % 2:
        raise CameraError(f"side-by-side frame must have an even width, got shape {frame.shape}")
    w = frame.shape[1] // 2
    return frame[:, :w], frame[:, w:]


class OpenCvGrabber:
    """``cv2.VideoCapture`` on a device index, a video file or a URL; ``side_by_side`` splits
    each frame into left | right. OpenCV gives no exposure time: frames are stamped when read."""

    clock = staticmethod(time.monotonic)

    def __init__(
        self,
        source: str | int,
        layout: Layout = "mono",
        *,
        frame_size: tuple[int, int] | None = None,
        fps: float | None = None,
        capture_factory: Callable[[Any], Any] = cv2.VideoCapture,
    ):
        self.source = parse_source(source)
        self.layout = layout
        self.frame_size = frame_size  # (width, height) of the raw frame to request from a device
        self.fps = fps
        self.is_file = isinstance(self.source, str) and os.path.isfile(self.source) \
            and not self.source.startswith("/dev/")
        self._factory = capture_factory
        self._cap: Any = None

    def open(self) -> None:
        cap = self._factory(self.source)
        if not cap.isOpened():
            cap.release()
            raise CameraError(f"cannot open camera source {self.source!r}")
        if not self.is_file:
            if self.frame_size:
                cap.set(cv2.CAP_PROP_FRAME_WIDTH, self.frame_size[0])
                cap.set(cv2.CAP_PROP_FRAME_HEIGHT, self.frame_size[1])
            if self.fps:
                cap.set(cv2.CAP_PROP_FPS, self.fps)
        self._cap = cap

    def grab(self) -> Grab | None:
        ok, frame = self._cap.read()
        if not ok or frame is None:
            return None
        if frame.ndim == 2:
            frame = cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)
        if self.layout == "side_by_side":
            left, right = split_side_by_side(frame)
            return left, right, None, None
        return frame, None, None, None

    def release(self) -> None:
        if self._cap is not None:
            self._cap.release()
            self._cap = None


class LatestSlot:
    """A mailbox of one frame. Non-blocking ``put`` replaces an unread frame (counted in
    ``drops``); blocking ``put`` waits until the previous frame was taken (file replay)."""

    def __init__(self):
        self._cond = threading.Condition()
        self._item: CapturedFrame | None = None
        self.drops = 0
        self.closed = False

    def put(self, item: CapturedFrame, block: bool, stop: threading.Event) -> None:
        with self._cond:
            if block:
                while self._item is not None and not stop.is_set():
                    self._cond.wait(0.05)
            elif self._item is not None:
                self.drops += 1
            self._item = item
            self._cond.notify_all()

    def take(self, timeout: float = 0.0) -> CapturedFrame | None:
        """The newest unread frame, waiting up to ``timeout`` s; None if none (or closed)."""
        with self._cond:
            if self._item is None and timeout > 0 and not self.closed:
                self._cond.wait_for(lambda: self._item is not None or self.closed, timeout)
            item, self._item = self._item, None
            self._cond.notify_all()
            return item

    def close(self) -> None:
        with self._cond:
            self.closed = True
            self._cond.notify_all()


class CameraDriver:
    """Runs a :class:`Grabber` on a thread: reconnects a failing device every
    ``reconnect_delay_s``, stops at the end of a file (or restarts it with ``loop``), checks and
    rectifies each frame against ``calib`` and keeps only the latest one."""

    def __init__(
        self,
        grabber: Grabber,
        calib: StereoCalibration | None = None,
        *,
        blocking: bool | None = None,
        loop: bool = False,
        reconnect_delay_s: float = 0.5,
        clock: Callable[[], float] | None = None,
    ):
        self.grabber = grabber
        self.calib = calib
        self.blocking = grabber.is_file if blocking is None else blocking
        self.loop = loop
        self.reconnect_delay_s = reconnect_delay_s
        self.clock = clock or grabber.clock  # the clock the grabber's image times are on
        raw = calib is not None and calib.needs_rectification
        self._rectifier = Rectifier(calib) if raw else None
        self._slot = LatestSlot()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames = 0
        self.bad_frames = 0
        self.reconnects = 0
        self.open_failures = 0
        self.eof = False
        self.last_error = ""

    # --- control -------------------------------------------------------------------------------

    def start(self) -> "CameraDriver":
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="camera-capture", daemon=True)
            self._thread.start()
        return self

    def stop(self, timeout: float = 2.0) -> None:
        self._stop.set()
        self._slot.close()
        if self._thread is not None:
            self._thread.join(timeout)
            self._thread = None
        self.grabber.release()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def latest(self, timeout: float = 0.0) -> CapturedFrame | None:
        """The newest frame not yet returned, waiting up to ``timeout`` s; None if none came (or
        the driver has finished, e.g. at the end of a file)."""
        return self._slot.take(timeout)

    def stats(self) -> dict[str, Any]:
        return {"frames": self.frames, "drops": self._slot.drops, "bad_frames": self.bad_frames,
                "reconnects": self.reconnects, "open_failures": self.open_failures,
                "eof": self.eof, "last_error": self.last_error}

    # --- capture thread ------------------------------------------------------------------------

    def _check(self, left: np.ndarray, right: np.ndarray | None) -> str:
        """Why a frame is unusable, or ''."""
        c = self.calib
        for name, img in (("left", left), ("right", right)):
            if img is None:
                continue
            if img.dtype != np.uint8 or img.ndim != 3 or img.shape[2] != 3:
                return f"{name} image is not HxWx3 uint8 ({img.dtype}, {img.shape})"
            if c is not None and img.shape[:2] != (c.height, c.width):
                return (f"{name} image is {img.shape[1]}x{img.shape[0]}, "
                        f"calibration says {c.width}x{c.height}")
        return ""

    def _run(self) -> None:
        opened = False
        while not self._stop.is_set():
            if not opened:
                try:
                    self.grabber.open()
                    opened = True
                except CameraError as e:
                    self.open_failures += 1
                    self.last_error = str(e)
                    if self.grabber.is_file:  # a file that does not open will not start to
                        break
                    self._stop.wait(self.reconnect_delay_s)
                    continue
            try:
                got = self.grabber.grab()
            except (CameraError, cv2.error) as e:
                self.last_error = str(e)
                self.bad_frames += 1
                continue
            t_read = self.clock()
            if got is None:
                self.grabber.release()
                opened = False
                if self.grabber.is_file:
                    if self.loop:
                        continue
                    self.eof = True
                    break
                self.reconnects += 1
                self.last_error = "no frame from device; reconnecting"
                self._stop.wait(self.reconnect_delay_s)
                continue
            left, right, depth, t_image = got
            t = t_read if t_image is None else t_image
            why = self._check(left, right)
            if why:
                self.bad_frames += 1
                self.last_error = why
                continue
            if self._rectifier is not None:
                left, right = self._rectifier.rectify(left, right)
            self.frames += 1
            self._slot.put(CapturedFrame(left, right, depth, t, self.frames - 1), self.blocking,
                           self._stop)
        self._slot.close()
