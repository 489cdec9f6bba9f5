"""Camera driver: video files, side-by-side stereo, latest-frame slot, reconnects (the ZED SDK:
tests/test_zed.py)."""

from __future__ import annotations

import math
import time

import cv2
import numpy as np
import pytest

from fsactors.hw.camera import (
    CameraDriver,
    CameraError,
    CameraUnavailable,
    OpenCvGrabber,
    parse_source,
    split_side_by_side,
)
from fsactors.hw.stereo import Rectifier, StereoCalibration

W, H = 160, 120
CALIB = StereoCalibration(width=W, height=H, fx=100.0, fy=100.0, cx=79.5, cy=59.5, baseline_m=0.12)


def left_value(i):
    return 20 + 15 * i


def right_value(i):
    return 230 - 15 * i


def write_sbs_video(path, n):
    """An MJPG AVI of ``n`` side-by-side frames 2W x H: left and right flat grey by index."""
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (2 * W, H))
    assert vw.isOpened()
    for i in range(n):
        frame = np.empty((H, 2 * W, 3), np.uint8)
        frame[:, :W] = left_value(i)
        frame[:, W:] = right_value(i)
        vw.write(frame)
    vw.release()


def wait_until(cond, timeout=5.0):
    """Poll ``cond`` (a state check, not a timing assertion) until true or timeout."""
    end = time.monotonic() + timeout
    while not cond() and time.monotonic() < end:
        time.sleep(0.002)
    return cond()


def test_parse_source():
    assert parse_source(0) == 0 and parse_source(" 2 ") == 2
    assert parse_source("/dev/video0") == "/dev/video0"
    assert parse_source("run/cam.avi") == "run/cam.avi"
    with pytest.raises(CameraError):
        parse_source("  ")


def test_split_side_by_side():
    frame = np.zeros((4, 10, 3), np.uint8)
    frame[:, 5:] = 7
    left, right = split_side_by_side(frame)
    assert left.shape == right.shape == (4, 5, 3)
    assert left.max() == 0 and right.min() == 7
    with pytest.raises(CameraError, match="even width"):
        split_side_by_side(np.zeros((4, 9, 3), np.uint8))


def test_video_file_side_by_side_frame_count_and_eof(tmp_path):
    path = tmp_path / "sbs.avi"
    n = 12
    write_sbs_video(path, n)
    grabber = OpenCvGrabber(str(path), "side_by_side")
    assert grabber.is_file
    drv = CameraDriver(grabber, CALIB).start()
    frames = []
    while (f := drv.latest(timeout=5.0)) is not None:
        frames.append(f)
    drv.stop()
    assert len(frames) == n
    assert [f.seq for f in frames] == list(range(n))
    assert drv.eof and drv.stats()["drops"] == 0 and drv.stats()["frames"] == n
    for i, f in enumerate(frames):
        assert f.left.shape == f.right.shape == (H, W, 3)
        assert abs(f.left.mean() - left_value(i)) < 3  # MJPG is lossy
        assert abs(f.right.mean() - right_value(i)) < 3
        assert f.depth_m is None
    assert all(b.t_capture >= a.t_capture for a, b in zip(frames, frames[1:]))


def test_video_file_loop_restarts(tmp_path):
    path = tmp_path / "sbs.avi"
    write_sbs_video(path, 4)
    drv = CameraDriver(OpenCvGrabber(str(path), "side_by_side"), CALIB, loop=True).start()
    means = [drv.latest(timeout=5.0).left.mean() for _ in range(10)]
    drv.stop()
    assert not drv.eof
    assert [round(m / 15) for m in means[:8]] == [round(left_value(i % 4) / 15) for i in range(8)]


def test_wrong_frame_size_is_counted_not_fatal(tmp_path):
    path = tmp_path / "sbs.avi"
    write_sbs_video(path, 3)
    other = StereoCalibration(width=200, height=120, fx=100.0, fy=100.0, cx=99.5, cy=59.5,
                              baseline_m=0.12)
    drv = CameraDriver(OpenCvGrabber(str(path), "side_by_side"), other).start()
    assert drv.latest(timeout=5.0) is None
    drv.stop()
    assert drv.stats()["bad_frames"] == 3 and drv.frames == 0
    assert "calibration says 200x120" in drv.last_error


def test_missing_file_reports_and_ends(tmp_path):
    path = tmp_path / "missing.avi"
    path.write_bytes(b"not a video")
    drv = CameraDriver(OpenCvGrabber(str(path))).start()
    assert drv.latest(timeout=5.0) is None
    assert wait_until(lambda: not drv.running)
    drv.stop()
    assert drv.open_failures == 1 and str(path) in drv.last_error


class FakeDevice:
    """A device that delivers ``per_session`` frames per connection, refuses the second open,
    and stops opening after ``sessions`` connections."""

    def __init__(self, per_session=5, sessions=2):
        self.per_session, self.sessions = per_session, sessions
        self.opens = 0
        self.delivered = 0

    def __call__(self, source):
        self.opens += 1
        return FakeCapture(self, ok=self.opens != 2 and self.opens <= self.sessions + 1)


class FakeCapture:
    def __init__(self, dev, ok):
        self.dev, self.ok, self.left = dev, ok, dev.per_session

    def isOpened(self):
        return self.ok

    def set(self, *_):
        return True

    def read(self):
        if self.left == 0:
            return False, None
        self.left -= 1
        i = self.dev.delivered
        self.dev.delivered += 1
        return True, np.full((H, 2 * W, 3), i, np.uint8)

    def release(self):
        self.ok = False


def test_device_reconnects_and_counts_drops():
    dev = FakeDevice(per_session=5, sessions=2)
    grabber = OpenCvGrabber(0, "side_by_side", capture_factory=dev)
    assert not grabber.is_file
    drv = CameraDriver(grabber, CALIB, reconnect_delay_s=0.001)
    assert not drv.blocking  # a live device overwrites unread frames
    drv.start()
    assert wait_until(lambda: drv.frames == 10 and dev.opens >= 4)
    drv.stop()
    s = drv.stats()
    # nobody consumed: the first frame filled the slot, the other 9 replaced an unread frame
    assert s["frames"] == 10 and s["drops"] == 9
    assert s["reconnects"] >= 2 and s["open_failures"] >= 1 and not s["eof"]
    last = drv.latest()
    assert last.seq == 9 and last.left[0, 0, 0] == 9
    assert drv.latest() is None  # taken


def test_driver_rectifies_raw_input():
    dist = (-0.2, 0.05, 0.0, 0.0, 0.0)
    calib = CALIB.model_copy(update={"distortion_left": dist, "distortion_right": dist})
    frame = np.random.default_rng(0).integers(0, 255, (H, 2 * W, 3), dtype=np.uint8)

    class OneFrame(FakeCapture):
        def read(self):
            self.left, n = 0, self.left
            return (True, frame.copy()) if n else (False, None)

    dev = FakeDevice(per_session=1, sessions=1)
    drv = CameraDriver(OpenCvGrabber(0, "side_by_side",
                                     capture_factory=lambda s: OneFrame(dev, True)), calib,
                       reconnect_delay_s=0.001).start()
    got = drv.latest(timeout=5.0)
    drv.stop()
    want_l, want_r = Rectifier(calib).rectify(frame[:, :W], frame[:, W:])
    assert np.array_equal(got.left, want_l) and np.array_equal(got.right, want_r)
    assert not np.array_equal(got.left, frame[:, :W])


# --- the camera node ---------------------------------------------------------------------------

from fsactors.actors.base import NodeContext  # noqa: E402
from fsactors.actors.camera import CameraNode  # noqa: E402
from fsactors.messages import GroundTruthBoxes, StereoFrame, VehicleTruth  # noqa: E402

NO_BG = {"backgrounds": 0}


def sim_node(**params):
    node = CameraNode("cam", {"source": "sim", "render": NO_BG, **params})
    node.configure(NodeContext(seed=1))
    node.activate()
    return node


def test_sim_node_renders_from_truth_pose():
    node = sim_node()
    # car at (10, 20) heading north: a blue cone 5 m ahead on its left, a yellow one on its right
    node.on_params({"cones_xy": [[9.0, 25.0], [11.0, 25.0], [10.0, 10.0]],
                    "cones_color": [0, 1, 0]})
    node.on_timer(0.0)
    assert node.drain() == []  # nothing to render before a pose arrives
    node.on_input("truth", VehicleTruth(stamp=2.5, x=10.0, y=20.0, yaw=math.pi / 2), now=2.5)
    node.on_timer(2.52)
    out = dict(node.drain())
    frame, gt = out["frame"], out["gt"]
    assert isinstance(frame, StereoFrame) and isinstance(gt, GroundTruthBoxes)
    assert frame.stamp == gt.stamp == 2.5 and frame.trace == (("cam", 2.5),)
    assert frame.left.shape == frame.right.shape == (720, 1280, 3)
    assert frame.depth_m.shape == (720, 1280) and frame.depth_m.dtype == np.float32
    # the cone behind the car is not in view; the others are where base_link says
    assert np.allclose(np.sort(gt.xy_base, axis=0), [[5.0, -1.0], [5.0, 1.0]])
    blue = gt.boxes[gt.classes == 0][0]
    yellow = gt.boxes[gt.classes == 1][0]
    assert blue[2] < 639.5 < yellow[0]  # left of the car appears left in the image
    from fsactors.hw.stereo import box_depth

    assert box_depth(frame.depth_m, blue) == pytest.approx(5.0 - 0.6, rel=0.1)
    node.on_timer(2.55)
    assert node.drain() == []  # no new pose, no duplicate frame
    node.on_input("truth", VehicleTruth(stamp=2.6, x=float("nan"), y=20.0), now=2.6)
    assert node.health()["rejected_truth"] == 1 and node.health()["frames"] == 1


def test_sim_node_loads_a_track_file(tmp_path):
    from fsactors.sim import tracks
    from fsactors.sim.track_formats import save_track

    track = tracks.acceleration()
    path = save_track(track, tmp_path / "accel.csv", "eufs")
    node = sim_node(track=str(path), depth="none")
    assert len(node.cones_xy) == len(track.cones_xy)
    x, y, yaw = track.start_pose
    node.on_input("truth", VehicleTruth(stamp=0.0, x=x, y=y, yaw=yaw), now=0.0)
    node.on_timer(0.0)
    out = dict(node.drain())
    assert out["frame"].depth_m is None
    assert len(out["gt"].boxes) >= 6  # the lane ahead
    assert np.all(out["gt"].xy_base[:, 0] > 0)


def test_node_replays_a_side_by_side_file(tmp_path):
    path = tmp_path / "sbs.avi"
    write_sbs_video(path, 5)
    cam = tmp_path / "small.yaml"
    cam.write_text("calibration: {width: 160, height: 120, fx: 100.0, fy: 100.0, cx: 79.5, "
                   "cy: 59.5, baseline_m: 0.12}\nsgbm: {num_disparities: 16}\n")
    node = CameraNode("cam", {"source": str(path), "camera": str(cam)})
    node.configure(NodeContext(clock="lockstep"))
    node.activate()
    frames = []
    for k in range(400):
        done = node.health()["eof"]  # at EOF the slot may still hold the last frame: one more tick
        node.on_timer(k / 30)
        frames += [m for port, m in node.drain() if port == "frame"]
        if done:
            break
        time.sleep(0.005)
    node.shutdown()
    assert len(frames) == 5 and node.health()["drops"] == 0
    levels = [round(f.left.mean() / 15) for f in frames]
    assert levels == [round(left_value(i) / 15) for i in range(5)]
    assert all(f.depth_m.shape == (120, 160) for f in frames)
    assert all(f.trace == (("cam", f.stamp),) for f in frames)


def test_node_rejects_bad_settings():
    with pytest.raises(ValueError, match="sdk"):
        sim_node(depth="sdk")
    with pytest.raises(Exception):
        CameraNode("cam", {"source": "sim", "rate_hz": 0})
    from fsactors.hw.zed import zed_available

    if not zed_available()[0]:
        node = CameraNode("cam", {"source": "zed", "depth": "sdk"})
        with pytest.raises(CameraUnavailable):
            node.configure(NodeContext())
