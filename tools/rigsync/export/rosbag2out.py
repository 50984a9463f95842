"""rosbag2 export through `rosbags`: sensor_msgs/Imu, sensor_msgs/Image, geometry_msgs/PoseStamped for ROS users;
every other channel (PPS, HEALTH, TAGS, INNOVATION, TRIGGER, ...) as a rigsync_msgs/msg/<Type> message whose
definition (made from the type's columns) the bag carries, and the INS's whole output beside its pose."""
from __future__ import annotations

import json
import os
import re
import shutil
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from . import ExportContext


class Rosbag2Writer:
    """out/rosbag2/ (sqlite3 bag, ROS 2 Humble types); topics /rigsync/<channel>, stamps are t_ns."""

    wants_images = True

    def __init__(self, out: str, ctx: ExportContext) -> None:
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore
        if os.path.exists(out):
            shutil.rmtree(out)
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        self.ts = get_typestore(Stores.ROS2_HUMBLE)
        self.T = self.ts.types
        self.w = Writer(out, version=8)
        self.w.open()
        self.conns = {}
        self.counts = {}
        self.skipped_images = 0
        self.custom = {}            # rigsync type name -> (ROS type name, [(column, field, ROS field type)])

    def _conn(self, topic, msgtype):
        if topic not in self.conns:
            self.conns[topic] = self.w.add_connection(topic, msgtype, typestore=self.ts)
        return self.conns[topic]

    def _header(self, t_ns, frame):
        t = int(t_ns)
        return self.T["std_msgs/msg/Header"](
            stamp=self.T["builtin_interfaces/msg/Time"](sec=t // 1_000_000_000, nanosec=t % 1_000_000_000),
            frame_id=frame)

    def _put(self, topic, msgtype, t_ns, msg):
        self.w.write(self._conn(topic, msgtype), int(t_ns), self.ts.serialize_cdr(msg, msgtype))
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _custom_type(self, type_name, cols):
        """(ROS type name, fields) of a rigsync type's table row, registered in the typestore on first use."""
        if type_name in self.custom:
            return self.custom[type_name]
        from rosbags.typesys import get_types_from_msg

        from .mcapout import _is_list_col, _lcm_kinds
        kinds = _lcm_kinds(type_name)
        ros_of_lcm = {"boolean": "bool", "string": "string", "double": "float64", "float": "float32",
                      "byte": "uint8", "int8_t": "int8", "int16_t": "int16", "int32_t": "int32", "int64_t": "int64"}
        fields, used = [], set()
        for k, v in cols.items():
            f = re.sub(r"_+", "_", re.sub(r"[^a-z0-9_]", "_", k.lower())).strip("_")
            if not f or not f[0].isalpha() or f in used or f == "header":
                f = "f_" + f
            used.add(f)
            if isinstance(v, np.ndarray):
                rt = "bool" if v.dtype.kind == "b" or kinds.get(k) == "boolean" else \
                    "int64" if v.dtype.kind in "iu" else "float64"
                if v.ndim == 2:
                    rt += "[]"
            elif str(kinds.get(k, "")).startswith("rigsync."):
                f, rt = f + "_json", "json"      # nested rigsync structs (tag detections): one JSON string
            else:
                base = ros_of_lcm.get(kinds.get(k), "string")
                rt = base + "[]" if _is_list_col(v) else base
                if kinds.get(k) == "byte" and not _is_list_col(v):
                    rt = "uint8[]"
            fields.append((k, f, rt))
        ros = "rigsync_msgs/msg/" + "".join(w.capitalize() for w in type_name.removesuffix("_t").split("_"))
        text = "std_msgs/Header header\n" + "".join(f"{'string' if rt == 'json' else rt} {f}\n" for _, f, rt in fields)
        self.ts.register(get_types_from_msg(text, ros))
        self.custom[type_name] = (ros, fields)
        return self.custom[type_name]

    def _write_custom(self, topic, type_name, cols):
        from .mcapout import _jsonable
        ros, fields = self._custom_type(type_name, cols)
        M = self.T[ros]
        t = cols["t_ns"]
        conv = []
        for k, f, rt in fields:
            v = cols.get(k)
            if v is None:
                conv.append((f, rt, None))
            elif isinstance(v, np.ndarray):
                conv.append((f, rt, v.astype(bool).tolist() if rt == "bool" else
                             (v.astype(np.float64) if rt.endswith("[]") else v.tolist())))
            else:
                conv.append((f, rt, v))
        frame = topic.rsplit("/", 1)[-1].lower()
        for i in range(len(t)):
            kw = {}
            for f, rt, vals in conv:
                x = None if vals is None else vals[i]
                if rt.endswith("[]"):
                    dt = {"float64[]": np.float64, "int64[]": np.int64, "uint8[]": np.uint8, "int8[]": np.int8,
                          "int32[]": np.int32, "int16[]": np.int16, "float32[]": np.float32}.get(rt)
                    if dt is None:           # string[] / bool[]
                        kw[f] = [] if x is None else [("" if e is None else e) if rt == "string[]" else bool(e)
                                                      for e in x]
                    elif isinstance(x, bytes):
                        kw[f] = np.frombuffer(x, np.uint8)
                    else:
                        kw[f] = np.asarray([] if x is None else x, dt)
                elif rt == "json":
                    kw[f] = json.dumps(_jsonable(x), separators=(",", ":"), allow_nan=False)
                elif rt == "string":
                    kw[f] = "" if x is None else str(x)
                elif rt == "bool":
                    kw[f] = bool(x)
                elif rt.startswith("float"):
                    kw[f] = float("nan") if x is None else float(x)
                else:
                    kw[f] = 0 if x is None else int(x)
            self._put(topic, ros, t[i], M(header=self._header(t[i], frame), **kw))

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        from .traj import trajectory_columns
        T = self.T
        topic = "/rigsync/" + channel
        t = cols["t_ns"]
        V3, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Quaternion"]
        if type_name == "imu_t":
            g = np.stack([cols[f"gyro_{c}_rad_s"] for c in "xyz"], 1)
            a = np.stack([cols[f"accel_{c}_m_s2"] for c in "xyz"], 1)
            no_orient = np.zeros(9)
            no_orient[0] = -1.0                  # REP 145: orientation not provided
            zero9 = np.zeros(9)
            for i in range(len(t)):
                msg = T["sensor_msgs/msg/Imu"](
                    header=self._header(t[i], "imu"), orientation=Q(x=0.0, y=0.0, z=0.0, w=1.0),
                    orientation_covariance=no_orient,
                    angular_velocity=V3(x=float(g[i, 0]), y=float(g[i, 1]), z=float(g[i, 2])),
                    angular_velocity_covariance=zero9,
                    linear_acceleration=V3(x=float(a[i, 0]), y=float(a[i, 1]), z=float(a[i, 2])),
                    linear_acceleration_covariance=zero9)
                self._put(topic, "sensor_msgs/msg/Imu", t[i], msg)
            return
        if type_name == "image_t" and images is not None:
            for i, data in enumerate(images):
                fmt = cols["pixel_format"][i]
                enc = {"Mono8": "mono8", "Mono16": "mono16", "Mono12": "mono16"}.get(fmt)
                if data is None or int(cols["encoding"][i]) != 0 or enc is None:
                    self.skipped_images += 1
                    continue
                msg = T["sensor_msgs/msg/Image"](
                    header=self._header(t[i], "cam0"), height=int(cols["height"][i]), width=int(cols["width"][i]),
                    encoding=enc, is_bigendian=0, step=int(cols["stride"][i]),
                    data=np.frombuffer(bytes(data), np.uint8))
                self._put(topic, "sensor_msgs/msg/Image", t[i], msg)
            return
        tr = trajectory_columns(type_name, cols)
        if tr is not None:
            tt, p, q, _ = tr
            P, Pose, PS = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Pose"], T["geometry_msgs/msg/PoseStamped"]
            for k in range(len(tt)):
                msg = PS(header=self._header(tt[k], "site"),
                         pose=Pose(position=P(x=float(p[k, 0]), y=float(p[k, 1]), z=float(p[k, 2])),
                                   orientation=Q(x=float(q[k, 1]), y=float(q[k, 2]), z=float(q[k, 3]),
                                                 w=float(q[k, 0]))))
                self._put(topic, "geometry_msgs/msg/PoseStamped", tt[k], msg)
            if type_name == "ins_t":                # the INS's whole output too, not only its local pose
                self._write_custom(topic + "/data", type_name, cols)
            return
        self._write_custom(topic, type_name, cols)

    def close(self, manifest: dict) -> None:
        self.w.close()
        manifest["rosbag2"] = {"topics": dict(self.counts), "images_not_exported": self.skipped_images,
                               "custom_types": {t: ros for t, (ros, _) in self.custom.items()}}
