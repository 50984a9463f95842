"""rosbag2 export through `rosbags`: sensor_msgs/Imu, sensor_msgs/Image, geometry_msgs/PoseStamped for ROS users."""
from __future__ import annotations

import os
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

    def close(self, manifest: dict) -> None:
        self.w.close()
        manifest["rosbag2"] = {"topics": dict(self.counts), "images_not_exported": self.skipped_images}
