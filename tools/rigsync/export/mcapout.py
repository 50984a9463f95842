"""MCAP export Foxglove opens: the Foxglove SDK's own schemas and encoding (protobuf) for poses, transforms,
images and location; the rigsync types as JSON under a JSON schema made from the LCM type (booleans boolean,
missing numbers null)."""
from __future__ import annotations

import base64
import json
import os
from typing import TYPE_CHECKING

import numpy as np
from mcap.writer import CompressionType, Writer

if TYPE_CHECKING:
    from . import ExportContext

SITE_FRAME = "site"


def _fg():
    """foxglove.messages (the Foxglove SDK, foxglove-sdk on PyPI): its schemas are the official ones."""
    try:
        import foxglove.messages as fg
    except ImportError as e:         # pragma: no cover - a pinned dependency (tools/requirements.txt)
        raise ImportError("the MCAP export needs the Foxglove SDK: pip install -r tools/requirements.txt "
                          "(foxglove-sdk)") from e
    return fg


def _stamp(t_ns):
    t = int(t_ns)
    return {"sec": t // 1_000_000_000, "nsec": t % 1_000_000_000}


def _fg_stamp(fg, t_ns):
    t = int(t_ns)
    return fg.Timestamp(sec=t // 1_000_000_000, nsec=t % 1_000_000_000)


def _jsonable(v):
    if hasattr(v, "__slots__") and hasattr(v, "_get_packed_fingerprint"):
        return {k: _jsonable(getattr(v, k)) for k in v.__slots__}    # a nested LCM struct
    if isinstance(v, (bool, np.bool_)):
        return bool(v)
    if isinstance(v, (np.integer,)):
        return int(v)
    if isinstance(v, (float, np.floating)):
        f = float(v)
        return f if np.isfinite(f) else None
    if isinstance(v, (list, tuple, np.ndarray)):
        return [_jsonable(x) for x in v]
    if isinstance(v, bytes):
        return base64.b64encode(v).decode()
    return v


def _lcm_kinds(type_name):
    """{field: LCM type name} of a rigsync type's top-level fields ({} when the type is unknown)."""
    import rigsync
    cls = getattr(rigsync, type_name, None)
    if cls is None or not hasattr(cls, "__typenames__"):
        return {}
    return dict(zip(cls.__slots__, cls.__typenames__))


_NUMBER = {"type": ["number", "null"]}           # NaN (a value the device did not send) is written as null
_JSON_OF_LCM = {"boolean": {"type": "boolean"}, "string": {"type": "string"}, "double": _NUMBER, "float": _NUMBER,
                "byte": {"type": "integer"}, "int8_t": {"type": "integer"}, "int16_t": {"type": "integer"},
                "int32_t": {"type": "integer"}, "int64_t": {"type": "integer"}}


def json_schema(type_name: str, cols: dict) -> dict:
    """JSON schema of the table row of a rigsync type: from the column's dtype, booleans from the LCM type."""
    kinds = _lcm_kinds(type_name)
    props = {}
    for k, v in cols.items():
        lk = kinds.get(k)
        if isinstance(v, np.ndarray) and v.ndim == 2:
            props[k] = {"type": "array", "items": _NUMBER}
        elif isinstance(v, np.ndarray):
            if v.dtype.kind == "b" or lk == "boolean":
                props[k] = {"type": "boolean"}
            elif v.dtype.kind in "iu":
                props[k] = {"type": "integer"}
            else:
                props[k] = _NUMBER
        elif lk in _JSON_OF_LCM:
            props[k] = {"type": "array", "items": _JSON_OF_LCM[lk]} if _is_list_col(v) else _JSON_OF_LCM[lk]
        else:
            props[k] = {"type": "array"} if _is_list_col(v) else {"type": ["string", "null"]}
    return {"$schema": "https://json-schema.org/draft/2020-12/schema", "type": "object",
            "title": f"rigsync.{type_name}", "properties": props, "required": list(props),
            "additionalProperties": False}


def _is_list_col(v):
    return any(isinstance(x, (list, tuple, np.ndarray)) for x in v[:8])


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

    def _channel(self, topic, schema_name, schema_encoding, schema_data, message_encoding):
        key = (topic, schema_name)
        if key not in self.channels:
            if schema_name not in self.schemas:
                self.schemas[schema_name] = self.w.register_schema(name=schema_name, encoding=schema_encoding,
                                                                   data=schema_data)
            self.channels[key] = self.w.register_channel(topic=topic, message_encoding=message_encoding,
                                                         schema_id=self.schemas[schema_name])
        return self.channels[key]

    def _add(self, cid, topic, t_ns, data, seq):
        self.w.add_message(channel_id=cid, log_time=int(t_ns), publish_time=int(t_ns), sequence=int(seq) & 0xFFFFFFFF,
                           data=data)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def _put_fg(self, topic, msg, t_ns, seq):
        """A Foxglove SDK message: its official schema (protobuf) and its own encoding."""
        sch = type(msg).get_schema()
        cid = self._channel(topic, sch.name, sch.encoding, bytes(sch.data), "protobuf")
        self._add(cid, topic, t_ns, msg.encode(), seq)

    def _put(self, topic, schema_name, schema, t_ns, obj, seq):
        cid = self._channel(topic, schema_name, "jsonschema", json.dumps(schema).encode(), "json")
        self._add(cid, topic, t_ns, json.dumps(obj, separators=(",", ":"), allow_nan=False).encode(), seq)

    def write(self, channel: str, type_name: str, cols: dict[str, np.ndarray], images: list[bytes] | None) -> None:
        from .traj import trajectory_columns
        t = cols["t_ns"]
        seq = cols["seq"]
        n = len(t)
        topic = "/" + channel
        fg = _fg()
        tr = trajectory_columns(type_name, cols)
        if tr is not None:
            tt, p, q, _ = tr
            sel = np.flatnonzero(cols["has_local"] != 0) if type_name == "ins_t" else np.arange(n)
            for k, i in enumerate(sel):
                pos = fg.Vector3(x=float(p[k, 0]), y=float(p[k, 1]), z=float(p[k, 2]))
                rot = fg.Quaternion(x=float(q[k, 1]), y=float(q[k, 2]), z=float(q[k, 3]), w=float(q[k, 0]))
                self._put_fg(topic, fg.PoseInFrame(timestamp=_fg_stamp(fg, tt[k]), frame_id=SITE_FRAME,
                                                   pose=fg.Pose(position=pos, orientation=rot)), tt[k], seq[i])
                self._put_fg("/tf", fg.FrameTransform(timestamp=_fg_stamp(fg, tt[k]), parent_frame_id=SITE_FRAME,
                                                      child_frame_id=channel.lower(), translation=pos,
                                                      rotation=rot), tt[k], seq[i])
        if type_name == "ins_t":
            for i in range(n):
                if not np.isfinite(cols["lat_deg"][i]):
                    continue   # the INS sent no position in this output (ins_t.valid): no fix
                sig = [float(cols[f"pos_sigma_{c}_m"][i]) for c in "yxz"]       # east, north, up
                known = all(np.isfinite(sig))
                self._put_fg(topic + "/fix", fg.LocationFix(
                    timestamp=_fg_stamp(fg, t[i]), frame_id=channel.lower(), latitude=float(cols["lat_deg"][i]),
                    longitude=float((cols["lon_deg"][i] + 180.0) % 360.0 - 180.0),
                    altitude=float(cols["alt_m"][i]),
                    position_covariance=[sig[0] ** 2, 0, 0, 0, sig[1] ** 2, 0, 0, 0, sig[2] ** 2] if known else
                    [0.0] * 9,
                    position_covariance_type=fg.LocationFixPositionCovarianceType.DiagonalKnown if known else
                    fg.LocationFixPositionCovarianceType.Unknown), t[i], seq[i])
        if type_name == "image_t" and images is not None:
            for i, data in enumerate(images):
                if data is None:
                    continue
                data = bytes(data)
                if int(cols["encoding"][i]) == 1:
                    self._put_fg(topic, fg.CompressedImage(timestamp=_fg_stamp(fg, t[i]), frame_id="cam0",
                                                           format="png", data=data), t[i], seq[i])
                else:
                    fmt = cols["pixel_format"][i]
                    enc = {"Mono8": "mono8", "Mono16": "mono16", "Mono12": "mono16"}.get(fmt)
                    if enc is None:
                        continue
                    self._put_fg(topic, fg.RawImage(timestamp=_fg_stamp(fg, t[i]), frame_id="cam0",
                                                    width=int(cols["width"][i]), height=int(cols["height"][i]),
                                                    encoding=enc, step=int(cols["stride"][i]), data=data),
                                 t[i], seq[i])
            return
        if tr is not None:
            return
        # everything else: the table row as JSON under the rigsync type's own schema
        names = list(cols.keys())
        schema = json_schema(type_name, cols)
        booleans = {k for k, v in schema["properties"].items() if v.get("type") == "boolean"}
        cid_name = f"rigsync.{type_name}"
        vals = []
        for k in names:
            v = cols[k]
            if k in booleans and isinstance(v, np.ndarray):
                vals.append(v.astype(bool).tolist())
            elif isinstance(v, np.ndarray):
                vals.append(v.tolist())
            else:
                vals.append(v)
        for i in range(n):
            obj = {k: _jsonable(vals[j][i]) for j, k in enumerate(names)}
            self._put(topic, cid_name, schema, t[i], obj, seq[i])

    def close(self, manifest: dict) -> None:
        self.w.finish()
        self.f.close()
        manifest["mcap"] = {"file": os.path.basename(self.path), "topics": dict(self.counts)}
