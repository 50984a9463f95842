"""MCAP export Foxglove opens: its JSON schemas for poses, transforms, images and location; JSON for the rest."""
from __future__ import annotations

import base64
import json
import os
from typing import TYPE_CHECKING

import numpy as np
from mcap.writer import CompressionType, Writer

if TYPE_CHECKING:
    from . import ExportContext

_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

FOXGLOVE_SCHEMAS = {
    "foxglove.PoseInFrame": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    "foxglove.FrameTransform": {"type": "object", "properties": {
        "timestamp": _TIME, "parent_frame_id": {"type": "string"}, "child_frame_id": {"type": "string"},
        "translation": _VEC3, "rotation": _QUAT}},
    "foxglove.RawImage": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "width": {"type": "integer"},
        "height": {"type": "integer"}, "encoding": {"type": "string"}, "step": {"type": "integer"},
        "data": {"type": "string", "contentEncoding": "base64"}}},
    "foxglove.CompressedImage": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "format": {"type": "string"},
        "data": {"type": "string", "contentEncoding": "base64"}}},
    "foxglove.LocationFix": {"type": "object", "properties": {
        "timestamp": _TIME, "frame_id": {"type": "string"}, "latitude": {"type": "number"},
        "longitude": {"type": "number"}, "altitude": {"type": "number"},
        "position_covariance": {"type": "array", "items": {"type": "number"}},
        "position_covariance_type": {"type": "integer"}}},
}

SITE_FRAME = "site"


def _stamp(t_ns):
    t = int(t_ns)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def _jsonable(v):
    if hasattr(v, "__slots__") and hasattr(v, "_get_packed_fingerprint"):
        return {k: _jsonable(getattr(v, k)) for k in v.__slots__}    # a nested LCM struct
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (np.floating,)):
        f = float(v)
        return f if np.isfinite(f) else None
    if isinstance(v, (np.bool_,)):
        return bool(v)
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, bytes):
        return base64.b64encode(v).decode()
    return v


class McapWriter:
    """out/mcap/rigsync.mcap: /<channel> topics; poses also as /tf FrameTransforms, INS also as LocationFix."""

    wants_images = True

    def __init__(self, out: str, ctx: ExportContext) -> None:
        os.makedirs(out, exist_ok=True)
        self.path = os.path.join(out, "rigsync.mcap")
        self.f = open(self.path, "wb")
        self.w = Writer(self.f, compression=CompressionType.ZSTD)
        self.w.start(profile="", library="rigsync export")
        self.schemas = {}
        self.channels = {}
        self.counts = {}

    def _channel(self, topic, schema_name, schema):
        key = (topic, schema_name)
        if key not in self.channels:
            if schema_name not in self.schemas:
                self.schemas[schema_name] = self.w.register_schema(
                    name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode())
            self.channels[key] = self.w.register_channel(topic=topic, message_encoding="json",
                                                         schema_id=self.schemas[schema_name])
        return self.channels[key]

    def _put(self, topic, schema_name, schema, t_ns, obj, seq):
        cid = self._channel(topic, schema_name, schema)
        self.w.add_message(channel_id=cid, log_time=int(t_ns), publish_time=int(t_ns), sequence=int(seq) & 0xFFFFFFFF,
                           data=json.dumps(obj, separators=(",", ":")).encode())
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        from .traj import trajectory_columns
        t = cols["t_ns"]
        seq = cols["seq"]
        n = len(t)
        topic = "/" + channel
        tr = trajectory_columns(type_name, cols)
        if tr is not None:
            tt, p, q, _ = tr
            sel = np.flatnonzero(cols["has_local"] != 0) if type_name == "ins_t" else np.arange(n)
            for k, i in enumerate(sel):
                pose = {"position": dict(zip("xyz", map(float, p[k]))),
                        "orientation": {"x": float(q[k, 1]), "y": float(q[k, 2]), "z": float(q[k, 3]),
                                        "w": float(q[k, 0])}}
                self._put(topic, "foxglove.PoseInFrame", FOXGLOVE_SCHEMAS["foxglove.PoseInFrame"], tt[k],
                          {"timestamp": _stamp(tt[k]), "frame_id": SITE_FRAME, "pose": pose}, seq[i])
                self._put("/tf", "foxglove.FrameTransform", FOXGLOVE_SCHEMAS["foxglove.FrameTransform"], tt[k],
                          {"timestamp": _stamp(tt[k]), "parent_frame_id": SITE_FRAME,
                           "child_frame_id": channel.lower(), "translation": pose["position"],
                           "rotation": pose["orientation"]}, seq[i])
        if type_name == "ins_t":
            for i in range(n):
                if not np.isfinite(cols["lat_deg"][i]):
                    continue   # the INS sent no position in this output (ins_t.valid): no fix
                self._put(topic + "/fix", "foxglove.LocationFix", FOXGLOVE_SCHEMAS["foxglove.LocationFix"], t[i],
                          {"timestamp": _stamp(t[i]), "frame_id": channel.lower(),
                           "latitude": float(cols["lat_deg"][i]),
                           "longitude": float((cols["lon_deg"][i] + 180.0) % 360.0 - 180.0),
                           "altitude": float(cols["alt_m"][i]),
                           "position_covariance": [float(cols["pos_sigma_y_m"][i]) ** 2, 0, 0,
                                                   0, float(cols["pos_sigma_x_m"][i]) ** 2, 0,
                                                   0, 0, float(cols["pos_sigma_z_m"][i]) ** 2],
                           "position_covariance_type": 2}, seq[i])
        if type_name == "image_t" and images is not None:
            for i, data in enumerate(images):
                if data is None:
                    continue
                data = bytes(data)
                if int(cols["encoding"][i]) == 1:
                    self._put(topic, "foxglove.CompressedImage", FOXGLOVE_SCHEMAS["foxglove.CompressedImage"], t[i],
                              {"timestamp": _stamp(t[i]), "frame_id": "cam0", "format": "png",
                               "data": base64.b64encode(data).decode()}, seq[i])
                else:
                    fmt = cols["pixel_format"][i]
                    enc = {"Mono8": "mono8", "Mono16": "mono16", "Mono12": "mono16"}.get(fmt)
                    if enc is None:
                        continue
                    self._put(topic, "foxglove.RawImage", FOXGLOVE_SCHEMAS["foxglove.RawImage"], t[i],
                              {"timestamp": _stamp(t[i]), "frame_id": "cam0", "width": int(cols["width"][i]),
                               "height": int(cols["height"][i]), "encoding": enc, "step": int(cols["stride"][i]),
                               "data": base64.b64encode(data).decode()}, seq[i])
            return
        if tr is not None:
            return
        # everything else: the table row as JSON under the rigsync type's own schema
        names = list(cols.keys())
        schema = {"type": "object", "title": f"rigsync.{type_name}", "properties": {}}
        for k in names:
            v = cols[k]
            if isinstance(v, np.ndarray) and v.ndim == 2:
                schema["properties"][k] = {"type": "array", "items": {"type": "number"}}
            elif isinstance(v, np.ndarray):
                schema["properties"][k] = {"type": "integer" if v.dtype.kind in "iub" else "number"}
            else:
                schema["properties"][k] = {}
        cid_name = f"rigsync.{type_name}"
        vals = [cols[k].tolist() if isinstance(cols[k], np.ndarray) else cols[k] for k in names]
        for i in range(n):
            obj = {k: _jsonable(vals[j][i]) for j, k in enumerate(names)}
            self._put(topic, cid_name, schema, t[i], obj, seq[i])

    def close(self, manifest: dict) -> None:
        self.w.finish()
        self.f.close()
        manifest["mcap"] = {"file": os.path.basename(self.path), "topics": dict(self.counts)}
