"""MCAP (Foxglove schemas) and rosbag2 (rosbags) exports read back with their own readers."""
import json
import os

import numpy as np
import pandas as pd
import pytest

from rigsync import export

import conftest_tools as ct


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("mcap")
    log = str(d / "rig.lcm")
    truth = ct.make_rig_log(log, duration_s=20.0, seed=5, image_hz=2.0)
    out = str(d / "out")
    man = export.export(log, out, ["mcap", "rosbag2", "parquet"])
    return log, out, truth, man


def test_export_mcap_every_message_is_valid_against_its_schema(exported):
    """The standard types carry the Foxglove SDK's own schemas (protobuf) and decode with them; every rigsync
    type's JSON message validates against its embedded JSON schema (jsonschema)."""
    log, out, truth, man = exported
    import foxglove.messages as fg
    import jsonschema
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    counts, schemas, first = {}, {}, {}
    validators = {}
    checked = {"json": 0, "protobuf": 0}
    proto = DecoderFactory()
    decoders = {}
    with open(os.path.join(out, "mcap", "rigsync.mcap"), "rb") as f:
        for schema, channel, msg in make_reader(f).iter_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            schemas.setdefault(channel.topic, set()).add(schema.name)
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                v = validators.get(schema.id)
                if v is None:
                    v = validators[schema.id] = jsonschema.Draft202012Validator(json.loads(schema.data))
                obj = json.loads(msg.data)
                v.validate(obj)
            else:
                assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
                official = getattr(fg, schema.name.split(".")[1]).get_schema()
                assert schema.data == bytes(official.data), schema.name        # the SDK's schema, unchanged
                dec = decoders.get(schema.id)
                if dec is None:
                    dec = decoders[schema.id] = proto.decoder_for("protobuf", schema)
                obj = dec(msg.data)
            checked[channel.message_encoding] += 1
            if channel.topic not in first:
                first[channel.topic] = (msg.log_time, obj)
    assert sum(checked.values()) == sum(counts.values()) and min(checked.values()) > 1000, checked
    for ch in ("POSE", "TRUTH", "IMU", "IMAGE", "INS", "HEALTH", "PPS", "TRIGGER", "FIX"):
        assert counts["/" + ch] == truth["counts"][ch], ch
    assert schemas["/POSE"] == {"foxglove.PoseInFrame"} and schemas["/IMAGE"] == {"foxglove.RawImage"}
    assert schemas["/tf"] == {"foxglove.FrameTransform"} and schemas["/INS/fix"] == {"foxglove.LocationFix"}
    assert schemas["/IMU"] == {"rigsync.imu_t"}
    pose = pd.read_parquet(os.path.join(out, "parquet", "TRUTH.parquet"))
    t, m = first["/TRUTH"]
    assert t == pose["t_ns"].iloc[0]
    assert (m.timestamp.seconds, m.timestamp.nanos) == (int(t) // 10**9, int(t) % 10**9)
    assert m.pose.position.x == pose["p_x_m"].iloc[0]
    assert m.pose.orientation.w == pose["q_site_from_body_w"].iloc[0]
    t, img = first["/IMAGE"]
    px = np.frombuffer(img.data, np.uint8).reshape(img.height, img.step)
    assert img.encoding == "mono8" and px[10, 20] == (10 + 20) * 2 + 0
    t, imu = first["/IMU"]
    assert imu["accel_z_m_s2"] == 9.80665 and imu["t_ns"] == t
    t, h = first["/HEALTH"]
    assert h["connected"] is True and h["t_refit"] is False        # booleans as booleans


def test_export_rosbag2_reads_back_with_rosbags(exported):
    log, out, truth, man = exported
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    imu_p = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    counts = {}
    with Reader(os.path.join(out, "rosbag2")) as r:
        types = {c.topic: c.msgtype for c in r.connections}
        assert types["/rigsync/IMU"] == "sensor_msgs/msg/Imu"
        assert types["/rigsync/IMAGE"] == "sensor_msgs/msg/Image"
        assert types["/rigsync/POSE"] == "geometry_msgs/msg/PoseStamped"
        k_imu = 0
        for conn, t, raw in r.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic == "/rigsync/IMU" and k_imu < 50:
                m = ts.deserialize_cdr(raw, conn.msgtype)
                assert t == imu_p["t_ns"].iloc[k_imu]
                assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
                assert m.angular_velocity.z == imu_p["gyro_z_rad_s"].iloc[k_imu]
                assert m.linear_acceleration.z == 9.80665 and m.orientation_covariance[0] == -1
                k_imu += 1
            if conn.topic == "/rigsync/IMAGE" and counts[conn.topic] == 3:
                m = ts.deserialize_cdr(raw, conn.msgtype)
                px = np.asarray(m.data).reshape(m.height, m.step)
                assert m.encoding == "mono8" and px[5, 7] == (5 + 7) * 2 + 2
    for ch in ("IMU", "IMAGE", "POSE", "TRUTH", "FIX", "INS"):
        assert counts["/rigsync/" + ch] == truth["counts"][ch], ch


def test_export_rosbag2_has_every_channel_and_every_message_deserialises(exported):
    """Every channel of the log is in the bag (custom rigsync_msgs types with their definitions in the bag), and
    every message deserialises with the types the bag itself declares."""
    log, out, truth, man = exported
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore
    ts = get_typestore(Stores.ROS2_HUMBLE)
    counts, n = {}, 0
    with Reader(os.path.join(out, "rosbag2")) as r:
        for c in r.connections:
            if c.msgtype.startswith("rigsync_msgs/"):
                assert c.msgdef.data, c.topic
                ts.register(get_types_from_msg(c.msgdef.data, c.msgtype))
        for conn, t, raw in r.messages():
            m = ts.deserialize_cdr(raw, conn.msgtype)
            assert m.header.stamp.sec * 10**9 + m.header.stamp.nanosec == t
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            n += 1
            if conn.topic == "/rigsync/HEALTH" and counts[conn.topic] == 1:
                assert m.connected is True and m.service == "rigsync-dmu11" and m.t_refit is False
            if conn.topic == "/rigsync/PPS" and counts[conn.topic] == 1:
                assert m.gps_s > 1_400_000_000 and m.source == "fifo:test"
    for ch, k in truth["counts"].items():
        assert counts.get("/rigsync/" + ch) == k, (ch, counts.get("/rigsync/" + ch), k)
    assert counts["/rigsync/INS/data"] == truth["counts"]["INS"]
    assert n == sum(man["rosbag2"]["topics"].values())


def test_export_mcap_and_rosbag2_hold_one_time_base(exported):
    """Samples before lock (FREE, host clock) are mapped onto GPS through the log's PPS: every file spans the
    log's 20 s, not 44 years."""
    log, out, truth, man = exported
    from mcap.reader import make_reader
    from rosbags.rosbag2 import Reader
    with open(os.path.join(out, "mcap", "rigsync.mcap"), "rb") as f:
        times = np.array([m.log_time for _, _, m in make_reader(f).iter_messages()], np.int64)
    assert times.min() > ct.GPS0_NS and np.ptp(times) < 22e9, (times.min(), np.ptp(times))
    with Reader(os.path.join(out, "rosbag2")) as r:
        times = np.array([t for _, t, _ in r.messages()], np.int64)
    assert times.min() > ct.GPS0_NS and np.ptp(times) < 22e9
    tb = man["time_base"]
    assert tb["base"] == "gps" and tb["free_samples_mapped"] > 600 and tb["free_samples_unmapped"] == 0
    pps = pd.read_parquet(os.path.join(out, "parquet", "PPS.parquet"))
    free = pps["sync"] == 0
    assert free.any() and pps["t_free_mapped"][free].all()
    # a FREE edge mapped onto GPS lands on its own GPS second
    assert np.abs(pps["t_ns"][free] - pps["gps_s"][free] * 10**9).max() < 2_000


def test_export_leaves_unmappable_free_samples_out_of_one_base_formats_and_counts_them(tmp_path):
    log = str(tmp_path / "nopps.lcm")
    truth = ct.make_rig_log(log, duration_s=12.0, seed=3, pps=False, image_hz=0)
    out = str(tmp_path / "out")
    man = export.export(log, out, ["mcap", "parquet"])
    n_free = int((truth["imu_sync"] == 0).sum())
    assert n_free > 100
    assert man["channels"]["IMU"]["t_free_unmapped"] == n_free
    assert man["time_base"]["unmapped_left_out_of"] == ["mcap"]
    assert man["mcap"]["topics"]["/IMU"] == truth["counts"]["IMU"] - n_free
    imu = pd.read_parquet(os.path.join(out, "parquet", "IMU.parquet"))
    assert len(imu) == truth["counts"]["IMU"] and not imu["t_free_mapped"].any()


def test_export_maps_a_host_time_labelled_locked_and_counts_it(tmp_path):
    """An INNOVATION stamped with a FREE fix's host time but sync LOCKED (seen from the estimator): on GPS in the
    files like every other sample, counted in the manifest."""
    import rigsync
    from rigsync.logwrite import write_events
    log = str(tmp_path / "mis.lcm")
    ct.make_rig_log(log, duration_s=8.0, seed=1, image_hz=0, imu=False)
    m = rigsync.innovation_t()
    host = 6_000_000_000
    m.header = ct._header(host, 0, 0, 0, 1)
    write_events(log, [(host + 5_000_000, "INNOVATION", m.encode())], append=True)
    man = export.export(log, str(tmp_path / "out"), ["mcap", "parquet"])
    assert man["channels"]["INNOVATION"]["t_host_time_labelled_gps"] == 1
    p = pd.read_parquet(os.path.join(str(tmp_path / "out"), "parquet", "INNOVATION.parquet"))
    assert p["t_free_mapped"].all() and abs(int(p["t_ns"].iloc[0]) - int(ct.host_to_gps(host))) < 2_000
