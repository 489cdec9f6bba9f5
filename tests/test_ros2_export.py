"""ROS 2 export: a recording's messages as CDR in rosbag2's MCAP layout, read back with a ROS 2
decoder library (mcap-ros2-support) and checked against the recorded messages."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from typer.testing import CliRunner

from fsactors import messages as m
from fsactors.cli import app
from fsactors.recording.recorder import Recorder
from fsactors.recording.ros2 import HORIZON_NS, export_ros2

IMU = m.ImuBatch(stamp=0.6, trace=(("imu", 0.6),), stamps=np.array([0.5925, 0.595, 0.5975, 0.6]),
                 gyro=np.array([[0.01, -0.02, 0.30], [0.0, 0.0, 0.31], [0.0, 0.0, 0.32],
                                [0.0, 0.0, 0.33]]),
                 accel=np.array([[1.0, 0.2, 9.8], [1.1, 0.2, 9.8], [1.2, 0.2, 9.8],
                                 [1.3, 0.2, 9.81]]))
FIX = m.GnssFix(stamp=0.4, lat_deg=49.3267123, lon_deg=8.5656456, alt_m=100.5, east=1.0,
                north=2.0, fix=m.FixType.RTK_FIXED, h_acc_m=0.03, num_sv=17)
NO_FIX = m.GnssFix(stamp=0.5, lat_deg=0.0, lon_deg=0.0)
STATE = m.VehicleState(stamp=0.61, x=3.0, y=-2.0, yaw=2.5, v=4.5, yaw_rate=0.1,
                       cov=np.array([[0.04, 0.01, 0.002, 0.0], [0.01, 0.09, 0.003, 0.0],
                                     [0.002, 0.003, 0.0025, 0.0], [0.0, 0.0, 0.0, 0.16]]))
TRUTH = m.VehicleTruth(stamp=0.6, x=3.1, y=-2.1, yaw=-2.9, v=4.4, yaw_rate=0.12)
CONES = m.ConeObservations(  # one cone of each colour, two blue, one of a class past the enum
    stamp=0.55, xy=np.array([[5.0, 1.5], [6.0, -1.5], [7.0, 1.4], [8.0, 0.0], [9.0, -1.4],
                             [10.0, 1.3], [11.0, 0.1]]),
    color=np.array([0, 1, 0, 2, 3, 4, 9]),
    cov=np.array([[[0.1 * (i + 1), 0.01], [0.01, 0.2 * (i + 1)]] for i in range(7)]))
MAP = m.ConeMap(stamp=0.5, xy=np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]),
                color=np.array([1, 1, 3]), ids=np.arange(3), n_obs=np.full(3, 4),
                visible=np.ones(3, bool))
COMMAND = m.ControlCommand(stamp=0.6, steer=-0.2345, accel=1.5, target_speed=7.25)
# topic, message, log time (s): the hosts' records reach the file a little out of order
RECORDED = [("gnss/fix", FIX, 0.4), ("gnss/fix", NO_FIX, 0.5), ("mapper/map", MAP, 0.5),
            ("sim/cones", CONES, 0.55), ("sim/truth", TRUTH, 0.6), ("ekf/state", STATE, 0.61),
            ("controller/command", COMMAND, 0.61), ("sim/imu", IMU, 0.6),
            ("ekf/heartbeat", m.Heartbeat(stamp=0.6, node="ekf"), 0.6),
            ("sim/can_rx", m.CanFrames(stamp=0.6, frames=(m.CanFrame(0x520, b"\x01"),)), 0.6)]


def write_recording(path: Path, recorded=RECORDED, **kw) -> Path:
    with Recorder(path, **kw) as rec:
        for topic, msg, t in recorded:
            rec.write(topic, msg, t)
    return path


def read_bag(mcap: Path) -> tuple[list[tuple[str, str, int, object]], object]:
    """Every message of the bag in file order as (topic, type, log time ns, decoded), and the
    summary."""
    with open(mcap, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        out = []
        for schema, channel, msg, decoded in reader.iter_decoded_messages(log_time_order=False):
            assert (schema.encoding, channel.message_encoding) == ("ros2msg", "cdr")
            out.append((channel.topic, schema.name, msg.log_time, decoded))
        return out, reader.get_summary()


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("ros2")
    result = export_ros2(write_recording(tmp / "run.mcap"))
    return result, *read_bag(result.mcap)


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def _yaw(q) -> float:
    assert q.x == 0.0 and q.y == 0.0
    return 2 * math.atan2(q.z, q.w)


def by_topic(msgs, topic):
    return [d for t, _, _, d in msgs if t == topic]


def test_every_channel_has_its_ros2_type_and_the_bag_is_chunked_and_indexed(exported):
    result, msgs, summary = exported
    assert result.mcap == result.bag_dir / "ros2_0.mcap"
    assert result.bag_dir == result.mcap.parent and result.bag_dir.name == "ros2"
    types = {t: name for t, name, _, _ in msgs}
    assert types == {"/sim/imu": "sensor_msgs/msg/Imu", "/gnss/fix": "sensor_msgs/msg/NavSatFix",
                     "/ekf/state": "nav_msgs/msg/Odometry", "/sim/truth": "nav_msgs/msg/Odometry",
                     "/tf": "tf2_msgs/msg/TFMessage",
                     "/sim/cones": "eufs_msgs/msg/ConeArrayWithCovariance",
                     "/mapper/map": "eufs_msgs/msg/ConeArrayWithCovariance",
                     "/controller/command": "ackermann_msgs/msg/AckermannDriveStamped"}
    assert result.topics == {t: (types[t], len(by_topic(msgs, t))) for t in types}
    assert summary.chunk_indexes and {c.compression for c in summary.chunk_indexes} == {"zstd"}
    assert summary.statistics.message_count == len(msgs)
    # the eufs definition travels in the file: the decoder needed nothing else
    eufs = next(s for s in summary.schemas.values() if s.name.startswith("eufs_msgs"))
    assert b"MSG: eufs_msgs/msg/ConeWithCovariance" in eufs.data


def test_a_schema_is_its_definition_then_each_type_it_uses_once():
    """rosbag2's ros2msg encoding: the type's own fields first, then every type it uses down
    to the primitives, each after 80 '=' and 'MSG: <package>/msg/<Name>'."""
    from fsactors.recording.ros2_msgs import ODOMETRY, schema_text

    own, *deps = schema_text(ODOMETRY).split("=" * 80 + "\nMSG: ")
    assert own.splitlines()[0] == "std_msgs/Header header"
    names = [d.splitlines()[0] for d in deps]
    assert sorted(names) == sorted({
        "std_msgs/msg/Header", "builtin_interfaces/msg/Time", "geometry_msgs/msg/Point",
        "geometry_msgs/msg/Quaternion", "geometry_msgs/msg/Vector3", "geometry_msgs/msg/Pose",
        "geometry_msgs/msg/PoseWithCovariance", "geometry_msgs/msg/Twist",
        "geometry_msgs/msg/TwistWithCovariance"})

def test_imu_samples_keep_their_own_stamps_and_values(exported):
    _, msgs, _ = exported
    imu = by_topic(msgs, "/sim/imu")
    assert [_stamp_s(i.header) for i in imu] == pytest.approx(IMU.stamps.tolist(), abs=1e-9)
    assert [t for topic, _, t, _ in msgs if topic == "/sim/imu"] == \
        [round(s * 1e9) for s in IMU.stamps]  # spread back from the batch's log time
    for i, g, a in zip(imu, IMU.gyro, IMU.accel):
        assert i.header.frame_id == "base_link"
        assert (i.angular_velocity.x, i.angular_velocity.y, i.angular_velocity.z) == tuple(g)
        assert (i.linear_acceleration.x, i.linear_acceleration.y,
                i.linear_acceleration.z) == tuple(a)
        assert i.orientation_covariance[0] == -1.0  # no orientation


def test_navsatfix_has_the_position_status_and_covariance(exported):
    _, msgs, _ = exported
    fix, none = by_topic(msgs, "/gnss/fix")
    assert (fix.latitude, fix.longitude, fix.altitude) == (FIX.lat_deg, FIX.lon_deg, FIX.alt_m)
    assert _stamp_s(fix.header) == pytest.approx(0.4)
    assert fix.status.status == 2 and fix.status.service == 1  # RTK: GBAS fix; GPS
    assert fix.position_covariance_type == 1  # approximated: the vertical is assumed
    assert fix.position_covariance[0] == fix.position_covariance[4] == pytest.approx(0.03 ** 2)
    assert none.status.status == -1 and none.position_covariance_type == 0
    assert list(none.position_covariance) == [0.0] * 9


def test_odometry_and_tf_carry_the_estimate_and_the_truth(exported):
    _, msgs, _ = exported
    (est,) = by_topic(msgs, "/ekf/state")
    assert est.header.frame_id == "map" and est.child_frame_id == "base_link"
    p = est.pose.pose
    assert (p.position.x, p.position.y, p.position.z) == (3.0, -2.0, 0.0)
    assert _yaw(p.orientation) == pytest.approx(STATE.yaw)
    assert (est.twist.twist.linear.x, est.twist.twist.angular.z) == (4.5, 0.1)
    cov = np.array(est.pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(cov[np.ix_([0, 1, 5], [0, 1, 5])], STATE.cov[:3, :3])
    assert cov[2, 2] == cov[3, 3] == cov[4, 4] == 0.0  # planar
    assert est.twist.covariance[0] == 0.16
    (truth,) = by_topic(msgs, "/sim/truth")
    assert truth.child_frame_id == "base_link_truth"
    assert _yaw(truth.pose.pose.orientation) == pytest.approx(TRUTH.yaw)
    tf = {t.transforms[0].child_frame_id: t.transforms[0] for t in by_topic(msgs, "/tf")}
    assert set(tf) == {"base_link", "base_link_truth"}
    assert all(t.header.frame_id == "map" for t in tf.values())
    assert (tf["base_link"].transform.translation.x, tf["base_link"].transform.translation.y) == \
        (3.0, -2.0)
    assert _yaw(tf["base_link_truth"].transform.rotation) == pytest.approx(TRUTH.yaw)
    assert _stamp_s(tf["base_link"].header) == pytest.approx(STATE.stamp)


def test_cones_are_sorted_by_colour_with_their_covariance(exported):
    _, msgs, _ = exported
    (obs,) = by_topic(msgs, "/sim/cones")
    assert obs.header.frame_id == "base_link"
    counts = {k: len(getattr(obs, k)) for k in ("blue_cones", "yellow_cones", "orange_cones",
                                                "big_orange_cones", "unknown_color_cones")}
    assert counts == {"blue_cones": 2, "yellow_cones": 1, "orange_cones": 1,
                      "big_orange_cones": 1, "unknown_color_cones": 2}
    second_blue = obs.blue_cones[1]
    assert (second_blue.point.x, second_blue.point.y) == (7.0, 1.4)
    assert list(second_blue.covariance) == CONES.cov[2].ravel().tolist()
    (cmap,) = by_topic(msgs, "/mapper/map")
    assert cmap.header.frame_id == "map"
    assert [(c.point.x, c.point.y) for c in cmap.yellow_cones] == [(1.0, 2.0), (3.0, 4.0)]
    assert len(cmap.big_orange_cones) == 1 and len(cmap.blue_cones) == 0


def test_the_command_is_an_ackermann_drive(exported):
    _, msgs, _ = exported
    (cmd,) = by_topic(msgs, "/controller/command")
    d = cmd.drive
    assert d.steering_angle == pytest.approx(COMMAND.steer, rel=1e-7)  # float32 on the wire
    assert (d.speed, d.acceleration) == (7.25, 1.5)
    assert _stamp_s(cmd.header) == pytest.approx(COMMAND.stamp)


def test_messages_are_written_in_log_time_order(exported, tmp_path):
    _, msgs, _ = exported
    times = [t for _, _, t, _ in msgs]
    assert times == sorted(times) and times[0] < round(0.6 * 1e9)  # the IMU spread back
    # records that reach the recording up to HORIZON_NS late still land in order; a later one
    # is written when it comes
    h = HORIZON_NS / 1e9
    late = [("controller/command", m.ControlCommand(stamp=t, steer=t), t)
            for t in (0.9, 0.2, 0.5, 0.2 + h, 0.3, 1.5 + h, 0.4)]
    res = export_ros2(write_recording(tmp_path / "late.mcap", late), tmp_path / "bag")
    got, _ = read_bag(res.mcap)
    assert [d.drive.steering_angle for _, _, _, d in got] == pytest.approx(
        [0.2, 0.3, 0.5, 0.9, 0.2 + h, 0.4, 1.5 + h], rel=1e-6)


def test_metadata_yaml_is_a_rosbag2_description_of_the_file(exported):
    result, msgs, _ = exported
    info = yaml.safe_load((result.bag_dir / "metadata.yaml").read_text())
    info = info["rosbag2_bagfile_information"]
    assert info["storage_identifier"] == "mcap" and info["version"] == 5
    assert info["relative_file_paths"] == [result.mcap.name] == [info["files"][0]["path"]]
    times = [t for _, _, t, _ in msgs]
    assert info["starting_time"]["nanoseconds_since_epoch"] == min(times)
    assert info["duration"]["nanoseconds"] == max(times) - min(times)
    assert info["message_count"] == info["files"][0]["message_count"] == len(msgs)
    topics = {t["topic_metadata"]["name"]: t for t in info["topics_with_message_count"]}
    assert {name: (t["topic_metadata"]["type"], t["message_count"])
            for name, t in topics.items()} == result.topics
    assert {t["topic_metadata"]["serialization_format"] for t in topics.values()} == {"cdr"}


def test_a_recording_cut_short_exports_what_it_holds(tmp_path):
    whole = write_recording(tmp_path / "whole.mcap")
    cut = tmp_path / "cut" / "run.mcap"
    cut.parent.mkdir()
    data = whole.read_bytes()
    cut.write_bytes(data[: len(data) // 3])  # in the middle of the messages
    out = CliRunner().invoke(app, ["export-ros2", str(cut)])
    assert out.exit_code == 0, out.output
    assert "ends early" in out.output and "/gnss/fix" in out.output
    msgs, _ = read_bag(cut.parent / "ros2" / "ros2_0.mcap")
    assert 0 < len(msgs) < len(read_bag(export_ros2(whole).mcap)[0])


def test_a_chunked_compressed_recording_exports_the_same(tmp_path, exported):
    """The raw channel in a chunked, zstd-compressed file (as the mcap library's writer makes
    it) gives the same bag as the unchunked recording."""
    import pickle

    from mcap.writer import CompressionType, Writer

    from fsactors.recording.recorder import RAW_ENCODING, raw_topic

    path = tmp_path / "chunked.mcap"
    with open(path, "wb") as f:
        w = Writer(f, compression=CompressionType.ZSTD, chunk_size=512)
        w.start()
        channels = {}
        for topic, msg, t in RECORDED:
            if topic not in channels:
                channels[topic] = w.register_channel(raw_topic(topic), RAW_ENCODING, 0)
            w.add_message(channels[topic], round(t * 1e9), pickle.dumps(msg), round(t * 1e9))
        w.finish()
    with open(path, "rb") as f:
        assert len(make_reader(f).get_summary().chunk_indexes) > 1
    msgs, _ = read_bag(export_ros2(path).mcap)
    _, want, _ = exported
    assert [(t, name, log) for t, name, log, _ in msgs] == \
        [(t, name, log) for t, name, log, _ in want]
    assert [repr(d) for *_, d in msgs] == [repr(d) for *_, d in want]

def test_the_command_prints_the_topics_and_where_the_bag_is(tmp_path):
    rec = write_recording(tmp_path / "run.mcap")
    out = CliRunner().invoke(app, ["export-ros2", str(rec), "--out", str(tmp_path / "bag")])
    assert out.exit_code == 0, out.output
    lines = out.output.splitlines()
    assert any(line.split() == ["/sim/imu", "sensor_msgs/msg/Imu", "4"] for line in lines)
    assert lines[-1].startswith(f"bag: {tmp_path / 'bag'}")
    assert sorted(p.name for p in (tmp_path / "bag").iterdir()) == ["bag_0.mcap", "metadata.yaml"]


@pytest.mark.parametrize("case", ["missing", "not_mcap", "no_raw", "nothing_to_export",
                                  "out_is_a_file"])
def test_bad_input_is_one_line_and_exit_2(tmp_path, case):
    rec = tmp_path / "run.mcap"
    out_dir = tmp_path / "ros2"
    if case == "not_mcap":
        rec.write_text("time,x,y\n0,1,2\n")
    elif case == "no_raw":
        write_recording(rec, raw=False)
    elif case == "nothing_to_export":
        write_recording(rec, [topic_msg for topic_msg in RECORDED if topic_msg[0] == "sim/can_rx"])
    elif case == "out_is_a_file":
        write_recording(rec)
        out_dir.write_text("")
    out = CliRunner().invoke(app, ["export-ros2", str(rec)])
    assert out.exit_code == 2, out.output
    (line,) = out.output.strip().splitlines()
    assert line.startswith("error: ") and "Traceback" not in out.output
    assert {"missing": "not found", "not_mcap": "not an MCAP file", "no_raw": "/fsactors/raw",
            "nothing_to_export": "no message to export",
            "out_is_a_file": "is a file"}[case] in line
    assert out_dir.is_file() if case == "out_is_a_file" else not out_dir.exists()


def test_a_runs_sensors_estimate_map_and_command_are_classes_the_export_maps():
    """The outputs a run records that the export turns into its six ROS 2 types (with the
    vision overlay's positioning node, whose cones take the simulator's place)."""
    from fsactors.actors import node_class
    from fsactors.recording.ros2_convert import CONVERTERS

    outputs = {"simulator": ("imu", "cones", "truth"), "gnss": ("fix",), "ekf": ("state",),
               "mapper": ("map",), "controller": ("command",), "positioning": ("cones",)}
    for kind, ports in outputs.items():
        for port in ports:
            assert node_class(kind).outputs[port] in CONVERTERS, (kind, port)
