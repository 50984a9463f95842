"""The status page's model of the rig: what LCM says (HEALTH, data channels, PPS, POSE, CAMERA, TAGS) and the disk.

Every message on the bus is counted per channel (the rate); messages of the rigsync types are decoded in a guard
(a malformed one is counted, never fatal). `snapshot(now)` turns it into the page's JSON, judging staleness at
`now`, so a sensor that stops turns red even though no message says so:

- a service is STOPPED when its HEALTH (1 Hz) is older than `health_timeout_s`;
- NO DATA when its data channel, which had a rate, has been silent for more than
  max(`min_stale_s`, `stale_periods` / rate);
- DISCONNECTED when its HEALTH says the device is not connected.
Anything else is OK (green); sync FREE/HOLDOVER and drops are shown beside it (amber), not as a failure.
"""
from __future__ import annotations

import collections
import os
import struct
import threading
import time
import zlib

SYNC_NAMES = {0: "FREE", 1: "LOCKED", 2: "HOLDOVER"}
AIDING_NAMES = {0: "INERTIAL", 1: "CAMERA", 2: "ZUPT"}
# header_t right after the 8-byte fingerprint: t_ns, t_host_ns, t_dev, seq, sync, t_sigma_ns (big-endian)
_HEADER = struct.Struct(">qqqqbf")
RATE_WINDOW_S = 2.0
THUMB_WIDTH = 320


def mono() -> float:
    return time.monotonic()


def png_gray(width: int, height: int, rows: list[bytes]) -> bytes:
    """An 8-bit greyscale PNG from its rows (zlib, no other library)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    raw = b"".join(b"\x00" + r for r in rows)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0)
    return b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b"")


def thumbnail(img, max_width: int = THUMB_WIDTH) -> tuple[bytes, int, int, int] | None:
    """(PNG, width, height, step) of a camera frame, decimated by an integer step; None for a layout it cannot read."""
    w, h, stride, fmt = img.width, img.height, img.stride, img.pixel_format
    data = img.data
    if w <= 0 or h <= 0:
        return None
    step = max(1, -(-w // max_width))
    if img.encoding == 1:  # PNG: decoded with OpenCV when it is there
        try:
            import cv2
            import numpy as np
            a = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_GRAYSCALE)
        except ImportError:
            return None
        if a is None:
            return None
        a = a[::step, ::step]
        return png_gray(a.shape[1], a.shape[0], [bytes(r) for r in a]), a.shape[1], a.shape[0], step
    if fmt == "Mono8":
        bpp, off = 1, 0
    elif fmt in ("Mono10", "Mono12", "Mono14", "Mono16"):
        bpp, off = 2, 1  # little-endian: the high byte (Mono12's top 4 bits are zero: scaled below)
    else:
        return None
    if stride < w * bpp or len(data) < stride * (h - 1) + w * bpp:
        return None
    shift = {"Mono10": 2, "Mono12": 4, "Mono14": 6}.get(fmt, 0)
    rows = []
    for y in range(0, h, step):
        r = data[y * stride + off: y * stride + w * bpp: step * bpp]
        if shift:
            r = bytes(min(255, b << shift) for b in r)
        rows.append(r)
    tw = len(rows[0])
    return png_gray(tw, len(rows), rows), tw, len(rows), step


class Channel:
    def __init__(self) -> None:
        self.arrivals: collections.deque[float] = collections.deque()
        self.count = 0
        self.first = None
        self.last = 0.0
        self.rate_hz = 0.0        # over the last RATE_WINDOW_S
        self.live_rate_hz = 0.0   # the last non-zero rate: what silence is judged against
        self.sync = None
        self.t_sigma_ns = None
        self.seq = None

    def add(self, now: float) -> None:
        self.count += 1
        if self.first is None:
            self.first = now
        self.last = now
        self.arrivals.append(now)

    def update_rate(self, now: float) -> None:
        while self.arrivals and self.arrivals[0] < now - RATE_WINDOW_S:
            self.arrivals.popleft()
        window = min(RATE_WINDOW_S, max(now - (self.first if self.first is not None else now), 1e-3))
        self.rate_hz = len(self.arrivals) / window
        if self.rate_hz > 0 and len(self.arrivals) >= 2:
            self.live_rate_hz = self.rate_hz


class RigState:
    """Fed from the LCM thread (`on_message`), read by the web threads (`snapshot`, `frame_png`)."""

    def __init__(self, types: dict, log_dir: str, health_timeout_s: float = 2.5, min_stale_s: float = 0.5,
                 stale_periods: float = 3.0, thumb_every_s: float = 0.5) -> None:
        self.lock = threading.Lock()
        self.types = types                      # type name -> class (rigsync.health_t, ...)
        self.by_fp = {cls._get_packed_fingerprint(): (name, cls) for name, cls in types.items()}
        self.log_dir = log_dir
        self.health_timeout_s = health_timeout_s
        self.min_stale_s = min_stale_s
        self.stale_periods = stale_periods
        self.thumb_every_s = thumb_every_s
        self.started = mono()
        self.channels: dict[str, Channel] = {}
        self.health: dict[str, tuple[float, object]] = {}
        self.pps = None
        self.pose = None
        self.malformed = 0
        self.frame = None          # dict: seq, width, height, thumb (PNG), tw, th, step, t
        self.tags: collections.OrderedDict[int, tuple[float, object]] = collections.OrderedDict()
        self.last_thumb = -1e9
        self.rec_sizes: collections.deque[tuple[float, str, int]] = collections.deque()

    # ---- the LCM side
    def on_message(self, channel: str, data: bytes, now: float | None = None) -> None:
        now = mono() if now is None else now
        with self.lock:
            ch = self.channels.get(channel)
            if ch is None:
                ch = self.channels[channel] = Channel()
            ch.add(now)
        kind = self.by_fp.get(bytes(data[:8]))
        if kind is None:
            return
        name, cls = kind
        if name not in ("header_t", "tag_detection_t") and len(data) >= 8 + _HEADER.size:
            _, _, _, seq, sync, sigma = _HEADER.unpack_from(data, 8)
            with self.lock:
                ch.sync, ch.t_sigma_ns, ch.seq = sync, sigma, seq
        if name not in ("health_t", "pps_t", "pose_t", "image_t", "tag_detections_t"):
            return
        if name == "image_t" and now - self.last_thumb < self.thumb_every_s:
            return
        try:
            msg = cls.decode(bytes(data))
        except Exception:  # any bytes: a malformed message is counted, never fatal
            with self.lock:
                self.malformed += 1
            return
        with self.lock:
            if name == "health_t":
                self.health[msg.service] = (now, msg)
            elif name == "pps_t":
                self.pps = (now, msg)
            elif name == "pose_t":
                self.pose = (now, msg)
            elif name == "tag_detections_t":
                self.tags[msg.image_seq] = (now, msg)
                while len(self.tags) > 16:
                    self.tags.popitem(last=False)
        if name == "image_t":
            self.last_thumb = now
            try:
                t = thumbnail(msg)
            except Exception:
                t = None
                with self.lock:
                    self.malformed += 1
            with self.lock:
                self.frame = {"seq": msg.header.seq, "width": msg.width, "height": msg.height, "t": now,
                              "format": msg.pixel_format, "thumb": t[0] if t else None,
                              "tw": t[1] if t else 0, "th": t[2] if t else 0, "step": t[3] if t else 1}

    # ---- the web side
    def frame_png(self) -> bytes | None:
        with self.lock:
            return self.frame["thumb"] if self.frame else None

    def _service(self, name: str, t_health: float, h, now: float) -> dict:
        ch = self.channels.get(h.channel) if h.channel else None
        health_age = now - t_health
        data_age = now - ch.last if ch and ch.count else None
        rate = ch.rate_hz if ch else 0.0
        stale_after = None
        if ch and ch.live_rate_hz > 0:
            stale_after = max(self.min_stale_s, self.stale_periods / ch.live_rate_hz)
        if health_age > self.health_timeout_s:
            state, why = "STOPPED", f"no HEALTH for {health_age:.1f} s"
        elif stale_after is not None and data_age is not None and data_age > stale_after:
            state, why = "NO DATA", f"nothing on {h.channel} for {data_age:.1f} s"
        elif not h.connected:
            state, why = "DISCONNECTED", h.status
        else:
            state, why = "OK", h.status
        sync = ch.sync if ch and ch.sync is not None else h.sync
        return {
            "service": name, "channel": h.channel, "device": h.device, "state": state, "ok": state == "OK",
            "why": why, "rate_hz": round(rate, 2), "samples": h.samples, "dropped": h.dropped,
            "checksum_errors": h.checksum_errors, "errors": h.errors, "skipped": h.skipped,
            "reconnects": h.reconnects, "sync": SYNC_NAMES.get(sync, str(sync)),
            "t_sigma_ns": None if not ch or ch.t_sigma_ns is None else round(ch.t_sigma_ns, 1),
            "health_age_s": round(health_age, 2), "data_age_s": None if data_age is None else round(data_age, 2),
            "status": h.status,
        }

    def _recording(self, now: float) -> dict:
        out = {"dir": self.log_dir, "state": "NO LOG", "ok": False, "file": None, "size_bytes": None,
               "rate_bytes_s": None, "disk_free_bytes": None, "disk_total_bytes": None, "disk_free_pct": None}
        try:
            st = os.statvfs(self.log_dir)
            out["disk_free_bytes"] = st.f_bavail * st.f_frsize
            out["disk_total_bytes"] = st.f_blocks * st.f_frsize
            out["disk_free_pct"] = round(100.0 * st.f_bavail / st.f_blocks, 1) if st.f_blocks else None
            logs = [e for e in os.scandir(self.log_dir) if e.is_file() and ".lcm" in e.name]
        except OSError as e:
            out["why"] = f"{self.log_dir}: {e.strerror}"
            return out
        if not logs:
            out["why"] = f"no log in {self.log_dir}"
            return out
        newest = max(logs, key=lambda e: e.stat().st_mtime)
        size = newest.stat().st_size
        self.rec_sizes.append((now, newest.name, size))
        while len(self.rec_sizes) > 2 and self.rec_sizes[1][0] < now - 3.0:
            self.rec_sizes.popleft()
        t0, name0, size0 = self.rec_sizes[0]
        grew = (name0 != newest.name) or size > size0
        span = now - t0
        out.update(file=newest.name, size_bytes=size)
        if span > 0 and name0 == newest.name:
            out["rate_bytes_s"] = round((size - size0) / span)
        age = time.time() - newest.stat().st_mtime
        if grew or age < 3.0:
            out.update(state="RECORDING", ok=True, why=f"{newest.name} growing")
        else:
            out.update(state="STALLED", why=f"{newest.name} unchanged for {age:.0f} s")
        return out

    def snapshot(self, now: float | None = None) -> dict:
        now = mono() if now is None else now
        with self.lock:
            for ch in self.channels.values():
                ch.update_rate(now)
            services = [self._service(n, t, h, now) for n, (t, h) in sorted(self.health.items())]
            pps = None
            if self.pps:
                t, p = self.pps
                age = now - t
                state = SYNC_NAMES.get(p.state, str(p.state))
                pps = {"state": state, "locked": p.state == 1 and age < self.health_timeout_s,
                       "sigma_ns": round(p.sigma_ns, 1), "gps_s": p.gps_s, "missing_edges": p.missing_edges,
                       "rejected_edges": p.rejected_edges, "age_s": round(age, 2), "source": p.source,
                       "stale": age > self.health_timeout_s}
            pose = None
            if self.pose:
                t, p = self.pose
                age = now - t
                pose = {"p_m": [round(v, 3) for v in p.p_m], "reliable": bool(p.reliable) and age < 2.0,
                        "reliable_flag": bool(p.reliable), "horiz_err_2sigma_m": round(p.horiz_err_2sigma_m, 3),
                        "aiding": AIDING_NAMES.get(p.aiding, str(p.aiding)), "since_fix_s": round(p.since_fix_s, 2),
                        "sync": SYNC_NAMES.get(p.header.sync, str(p.header.sync)), "t_ns": p.header.t_ns,
                        "age_s": round(age, 2), "q_site_from_body": [round(v, 4) for v in p.q_site_from_body]}
            camera = None
            if self.frame:
                f = self.frame
                tags = []
                hit = self.tags.get(f["seq"])
                if hit:
                    s = float(f["step"])
                    for d in hit[1].detections:
                        tags.append({"id": d.id, "corners": [[round(x / s, 1), round(y / s, 1)]
                                                             for x, y in d.corners_px],
                                     "center": [round(d.center_px[0] / s, 1), round(d.center_px[1] / s, 1)]})
                camera = {"seq": f["seq"], "width": f["width"], "height": f["height"], "format": f["format"],
                          "thumb_width": f["tw"], "thumb_height": f["th"], "has_thumb": f["thumb"] is not None,
                          "age_s": round(now - f["t"], 2), "tags": tags, "tags_known": hit is not None}
            channels = {n: {"rate_hz": round(c.rate_hz, 2), "count": c.count,
                            "age_s": round(now - c.last, 2)} for n, c in sorted(self.channels.items())}
            malformed = self.malformed
            rec_health = self.health.get("rigsync-recorder")
        rec = self._recording(now)
        if rec_health and now - rec_health[0] <= self.health_timeout_s and not rec_health[1].connected:
            # the recorder says it is not recording (the disk guard, lcm-logger restarting): that wins over the files
            rec.update(state="STOPPED", ok=False, why=rec_health[1].status)
        ok = bool(services) and all(s["ok"] for s in services) and rec["ok"]
        return {"ok": ok, "uptime_s": round(now - self.started, 1), "services": services, "pps": pps, "pose": pose,
                "camera": camera, "recording": rec, "channels": channels, "malformed": malformed,
                "wall_time": time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()) + " UTC"}
