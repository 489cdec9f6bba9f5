"""IOU tracker (Bochinski et al.) and the tracker node (depth from the frame)."""

from __future__ import annotations

import numpy as np
import pytest

from fsactors.actors.base import NodeContext
from fsactors.actors.tracker import TrackerNode
from fsactors.messages import Detections, StereoFrame
from fsactors.perception.iou_tracker import IouTracker


def _box(cx, cy, w=10.0, h=14.0):
    return [cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]


def test_ids_stable_for_moving_boxes_and_new_tracks_start():
    tr = IouTracker(iou_min=0.3, score_min=0.3, max_missed=0)
    ids = []
    for k in range(30):  # two cones drifting 1 px/frame (30 fps, far away), a third from k=10
        boxes = [_box(100 + k, 200), _box(300 - k, 210)]
        if k >= 10:
            boxes.append(_box(500, 250 + 0.5 * k))
        out = tr.update(np.array(boxes), np.full(len(boxes), 0.9), np.array([0, 1, 2][:len(boxes)]))
        ids.append(out.ids.tolist())
    assert all(i[:2] == [1, 2] for i in ids)
    assert all(i[2] == 3 for i in ids[10:])
    assert tr.next_id == 4


@pytest.mark.parametrize("predict", [False, True])
def test_prediction_keeps_fast_moving_cones(predict):
    """An approaching cone sweeping sideways ever faster (u = 100 + 0.5·k² px, 12 px wide box;
    frame-to-frame IoU < σ_IOU = 0.3 from k = 6): only the prediction keeps its identity."""
    tr = IouTracker(iou_min=0.3, predict=predict, pad_px=0.0)
    ids = [tr.update(np.array([_box(100 + 0.5 * k * k, 300, w=12)]), np.array([0.9]),
                     np.array([0])).ids[0] for k in range(12)]
    assert len(set(ids)) == (1 if predict else 6)


def test_highest_iou_wins_and_unmatched_tracks_end():
    tr = IouTracker(iou_min=0.3, max_missed=0)
    tr.update(np.array([_box(100, 100)]), np.array([0.9]), np.array([0]))
    # two candidates: shifted by 2 px (IoU 0.67) and by 5 px (IoU 0.33): the closer continues
    out = tr.update(np.array([_box(105, 100), _box(102, 100)]), np.array([0.9, 0.9]),
                    np.array([0, 0]))
    assert out.ids.tolist() == [2, 1]
    # a jump that leaves IoU < σ_IOU ends track 1 and starts a new one
    out = tr.update(np.array([_box(140, 100)]), np.array([0.9]), np.array([0]))
    assert out.ids.tolist() == [3]
    assert sorted(t.id for t in tr.tracks) == [3]


def test_max_missed_bridges_a_gap_and_low_scores_are_ignored():
    tr = IouTracker(max_missed=2, score_min=0.3)
    seq = [[_box(100, 100)], [], [_box(101, 100)], [], [], [], [_box(102, 100)]]
    got = []
    for boxes in seq:
        b = np.array(boxes).reshape(-1, 4)
        got.append(tr.update(b, np.full(len(b), 0.8), np.zeros(len(b), np.int64)).ids.tolist())
    assert got[2] == [1]  # one missed frame bridged
    assert got[6] == [2]  # three missed frames: the track had ended
    out = tr.update(np.array([_box(102, 100), _box(300, 100)]), np.array([0.9, 0.1]),
                    np.array([0, 0]))
    assert out.ids.tolist() == [2, -1]


def test_class_vote_confirmation_and_bad_input():
    tr = IouTracker(min_hits=3, score_confirm=0.5)
    classes = [1, 1, 0, 1]  # one misclassified frame
    outs = [tr.update(np.array([_box(100 + k, 100)]), np.array([0.6]), np.array([c]))
            for k, c in enumerate(classes)]
    assert [o.classes[0] for o in outs] == [1, 1, 1, 1]
    assert [bool(o.confirmed[0]) for o in outs] == [False, False, True, True]
    out = tr.update(np.array([[np.nan, 0, 10, 10], [5, 5, 4, 20]]), np.array([0.9, 0.9]),
                    np.array([0, 0]))
    assert out.ids.tolist() == [-1, -1]
    with pytest.raises(ValueError, match="boxes"):
        tr.update(np.zeros((2, 4)), np.zeros(1), np.zeros(2))


def test_tracker_node_depth_from_matching_frame():
    node = TrackerNode("tracker", {"max_missed": 1})
    node.configure(NodeContext())
    node.activate()
    depth = np.full((100, 200), np.nan, np.float32)
    depth[50:70, 40:60] = 7.5  # a cone's lower half
    depth[50:70, 120:140] = 12.0
    img = np.zeros((100, 200, 3), np.uint8)
    node.on_input("frame", StereoFrame(stamp=0.1, trace=(("cam", 0.1),), left=img,
                                       depth_m=depth), now=0.1)
    det = Detections(stamp=0.1, trace=(("cam", 0.1),),
                     boxes=np.array([[42.0, 40.0, 58.0, 70.0], [122.0, 40, 138, 70],
                                     [170, 10, 180, 20]]),
                     classes=np.array([0, 1, 2]), scores=np.array([0.9, 0.8, 0.1]),
                     image_size=(200, 100))
    node.on_input("detections", det, now=0.12)
    (port, out), = node.drain()
    assert port == "tracked" and out.trace == (("cam", 0.1),)
    assert out.track_ids.tolist() == [1, 2]  # the 0.1-score box is below σ_l
    np.testing.assert_allclose(out.depth_m, [7.5, 12.0])
    # detections whose frame never arrived: NaN depth, counted
    node.on_input("detections", Detections(stamp=0.2, boxes=det.boxes[:1], classes=det.classes[:1],
                                           scores=det.scores[:1], image_size=(200, 100)), 0.2)
    (_, out2), = node.drain()
    assert out2.track_ids.tolist() == [1] and np.isnan(out2.depth_m).all()
    assert node.health()["no_frame"] == 1


def test_tracker_node_matches_boxes_of_a_pair_without_depth():
    """A frame with a right image and no depth: each box is matched along its rows."""
    from tests.test_stereo import textured_pair

    from fsactors.hw.stereo import load_calibration

    calib = load_calibration("zed2i")
    left, right, _ = textured_pair(calib, 6.0, seed=4)
    node = TrackerNode("tracker", {})
    node.configure(NodeContext())
    node.activate()
    node.on_input("frame", StereoFrame(stamp=0.1, left=left, right=right), now=0.1)
    det = Detections(stamp=0.1, boxes=np.array([[600.0, 400, 630, 450], [200, 300, 230, 350]]),
                     classes=np.array([0, 1]), scores=np.array([0.9, 0.9]), image_size=(1280, 720))
    node.on_input("detections", det, now=0.1)
    (_, out), = node.drain()
    np.testing.assert_allclose(out.depth_m, 6.0, rtol=0.02)
    assert node.health()["stereo_matched"] == 2


def test_tracker_in_the_vision_graph_gets_each_frames_depth():
    """In a mission graph the camera's frame and the detector's boxes of it reach the tracker
    in the same lockstep step. The overlay lists ``detections`` first; the host delivers the
    tracker's declared order (frame first), so every box set finds its frame and is matched
    stereo (before this rule: no frame ever matched, and positions came from box size alone)."""
    from fsactors.app.mission_run import RunOptions
    from fsactors.graph.loader import build_graph
    from fsactors.runtime.inprocess import InProcess

    g, data = build_graph(RunOptions(mission="skidpad", perception="vision"))
    assert list(data["nodes"]["tracker"]["inputs"]) == ["detections", "frame"]
    seen = []
    run = InProcess(data, g.path, on_message=lambda topic, msg: seen.append(msg)
                    if topic == "tracker/tracked" else None)
    try:
        run.run_for(0.3)
        health = run.nodes["tracker"].health()
    finally:
        run.close()
    assert health["frames"] >= 8 and health["no_frame"] == 0
    depth = np.concatenate([m.depth_m for m in seen])
    assert len(depth) > 20 and np.isfinite(depth).mean() > 0.8
