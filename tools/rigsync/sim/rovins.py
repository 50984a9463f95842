"""Rovins simulator: iXblue Std Bin (V2..V5) telegrams or PHINS-standard ASCII bursts from a motion, into a
pseudo-terminal or UDP datagrams, with the true instant and pose of every output in a side file."""
from __future__ import annotations

import argparse
import errno
import math
import os
import random
import socket
import struct
import sys
import time

from .ptylink import open_pty_link

WGS84_A = 6378137.0
WGS84_F = 1 / 298.257223563
WGS84_E2 = WGS84_F * (2 - WGS84_F)
GPS_EPOCH_UNIX_S = 315964800

# status bits (iXblue INS interface): algo 1, system 1 and 2, sensor 2
ALGO1_NAVIGATION = 1 << 0
ALGO1_ALIGNMENT = 1 << 1
ALGO1_FINE_ALIGNMENT = 1 << 2
SYS1_INTERNAL_TIME = 1 << 24
SYS2_UTC_DETECTED = 1 << 9
SYS2_PPS_DETECTED = 1 << 11
SENSOR2_DEGRADED = 1 << 30

HEADER_BYTES = {2: 21, 3: 25, 4: 27, 5: 27}


def f32(x: float) -> float:
    return struct.unpack(">f", struct.pack(">f", x))[0]


def enu_to_geodetic(origin: tuple[float, float, float], e: float, n: float, u: float) -> tuple[float, float, float]:
    """Small-offset ENU -> lat, lon, h with the WGS84 radii of curvature at the origin (mm-exact over metres)."""
    lat0, lon0, h0 = origin
    phi = math.radians(lat0)
    s = math.sin(phi)
    w = math.sqrt(1 - WGS84_E2 * s * s)
    rn = WGS84_A / w                              # prime vertical
    rm = WGS84_A * (1 - WGS84_E2) / w ** 3        # meridian
    lat = lat0 + math.degrees(n / (rm + h0))
    lon = lon0 + math.degrees(e / ((rn + h0) * math.cos(phi)))
    return lat, lon, h0 + u


class CircleMotion:
    """A trolley pushed round a circle: heading follows the tangent, roll and pitch rock gently; ENU metres."""

    def __init__(self, radius_m: float = 4.0, period_s: float = 40.0, roll_amp_deg: float = 2.0,
                 pitch_amp_deg: float = 1.0) -> None:
        self.r = radius_m
        self.T = period_s
        self.ra = roll_amp_deg
        self.pa = pitch_amp_deg

    def at(self, t: float) -> dict[str, float]:
        w = 2 * math.pi / self.T
        ang = w * t
        e, n, u = self.r * math.sin(ang), self.r * math.cos(ang), 0.0
        v_e, v_n = self.r * w * math.cos(ang), -self.r * w * math.sin(ang)
        heading = math.degrees(math.atan2(v_e, v_n)) % 360.0
        roll = self.ra * math.sin(2 * math.pi * t / 3.0)
        pitch = self.pa * math.cos(2 * math.pi * t / 5.0)
        rate_z = -math.degrees(w)   # vessel frame xv3 up: turning clockwise seen from above
        return {"e": e, "n": n, "u": u, "v_e": v_e, "v_n": v_n, "v_u": 0.0, "heading": heading, "roll": roll,
                "pitch": pitch, "rate": (0.0, 0.0, rate_z), "accel": (0.0, 0.0, 9.81)}


class StaticMotion:
    """A rig standing still and level at a fixed heading (matches the DMU-11 simulator's static rig)."""

    def __init__(self, heading_deg: float = 30.0) -> None:
        self.heading = heading_deg

    def at(self, t: float) -> dict[str, float]:
        return {"e": 0.0, "n": 0.0, "u": 0.0, "v_e": 0.0, "v_n": 0.0, "v_u": 0.0, "heading": self.heading,
                "roll": 0.0, "pitch": 0.0, "rate": (0.0, 0.0, 0.0), "accel": (0.0, 0.0, 9.81)}


class TrajectoryMotion:
    """The rig's one motion (rigsync.sim.motion) seen by the INS at its mounting (the rig file's `ins:` section),
    with the INS's own small errors (motion.ins_errors: within the sigmas its telegrams state)."""

    def __init__(self, name: str, duration_s: float, seed: int = 0, rig_yaml: str | None = None) -> None:
        import numpy as np

        from . import motion
        self.np = np
        self.motion = motion
        self.m = motion.from_args(name, duration_s, seed, rig_yaml)
        self.err_t = np.arange(0.0, self.m.t_s[-1] + 0.1, 0.1)
        self.err = motion.ins_errors(self.err_t, seed)

    def _e(self, key, t):
        return [float(self.np.interp(t, self.err_t, self.err[key][:, i])) for i in range(3)]

    def at(self, t: float) -> dict[str, float]:
        np = self.np
        s = self.m.ins_point(t)
        p, v, R, w, a = s["p"][0], s["v"][0], s["R"][0], s["w"][0], s["a"][0]
        heading, roll, pitch = self.motion.heading_roll_pitch(R)
        ep, ea, ev = self._e("p", t), self._e("att", t), self._e("v", t)
        f_ins = R.T @ (a + np.array([0.0, 0.0, 9.80665]))
        return {"e": p[0] + ep[0], "n": p[1] + ep[1], "u": p[2] + ep[2], "v_e": v[0] + ev[0], "v_n": v[1] + ev[1],
                "v_u": v[2] + ev[2], "heading": (heading + ea[2]) % 360.0, "roll": roll + ea[0],
                "pitch": pitch + ea[1], "rate": tuple(float(x) for x in np.degrees(w)),
                "accel": tuple(float(x) for x in f_ins)}


def quat_from_hrp(heading_deg: float, roll_deg: float, pitch_deg: float) -> tuple[float, float, float, float]:
    """A unit quaternion (w, x, y, z) from heading/roll/pitch (Z-Y-X); the service passes it through as sent."""
    h, r, p = (math.radians(x) / 2 for x in (heading_deg, roll_deg, pitch_deg))
    ch, sh, cr, sr, cp, sp = math.cos(h), math.sin(h), math.cos(r), math.sin(r), math.cos(p), math.sin(p)
    return (ch * cp * cr + sh * sp * sr, ch * cp * sr - sh * sp * cr, ch * sp * cr + sh * cp * sr,
            sh * cp * cr - ch * sp * sr)


def encode_stdbin(version: int, counter: int, validity_100us: int, s: dict, date: tuple | None = None,
                  status: tuple[int, int, int] = (0, 0, 0), utc_validity: int | None = None,
                  with_quaternion: bool = True) -> bytes:
    """One Std Bin navigation telegram: attitude, sds, rates, accel, position, speed, date, status (+ UTC block)."""
    algo1, sys1, sys2 = status
    nav = b""
    mask = 0

    def add(bit, data):
        nonlocal nav, mask
        mask |= 1 << bit
        nav += data

    add(0, struct.pack(">fff", s["heading"], s["roll"], s["pitch"]))
    add(1, struct.pack(">fff", 0.05, 0.01, 0.01))
    add(5, struct.pack(">fff", *s["rate"]))
    add(6, struct.pack(">fff", *s["accel"]))
    add(7, struct.pack(">ddBf", s["lat"], s["lon"] % 360.0, 1, s["alt"]))
    add(8, struct.pack(">ffff", 0.02, 0.02, 0.0, 0.05))
    add(9, struct.pack(">fff", s["v_n"], s["v_e"], s["v_u"]))
    add(10, struct.pack(">fff", 0.01, 0.01, 0.01))
    if date:
        add(13, struct.pack(">BBH", date[2], date[1], date[0]))
    add(14, struct.pack(">II", 0, 0))
    add(15, struct.pack(">IIII", algo1, 0, 0, 0))
    add(16, struct.pack(">III", sys1, sys2, 0))
    add(17, struct.pack(">I", 0))
    if with_quaternion and version >= 3:
        add(26, struct.pack(">ffff", *quat_from_hrp(s["heading"], s["roll"], s["pitch"])))
    ext_nav = b""
    ext_nav_mask = 0
    if version >= 3:
        ext_nav_mask = 1 << 2
        ext_nav = struct.pack(">fff", *s["rate"])   # raw rotation rate
    ext = b""
    ext_mask = 0
    if utc_validity is not None:
        ext_mask |= 1 << 0
        ext += struct.pack(">IB", utc_validity & 0xFFFFFFFF, 0)
    size = HEADER_BYTES[version] + len(nav) + len(ext_nav) + len(ext) + 4
    hdr = b"IX" + struct.pack(">BI", version, mask)
    if version >= 3:
        hdr += struct.pack(">I", ext_nav_mask)
    hdr += struct.pack(">I", ext_mask)
    if version >= 4:
        hdr += struct.pack(">H", len(nav) + len(ext_nav))
    hdr += struct.pack(">HII", size, validity_100us & 0xFFFFFFFF, counter & 0xFFFFFFFF)
    body = hdr + nav + ext_nav + ext
    return body + struct.pack(">I", sum(body) & 0xFFFFFFFF)


def sentence(body: str) -> bytes:
    x = 0
    for c in body.encode():
        x ^= c
    return f"${body}*{x:02X}\r\n".encode()


def encode_ascii(s: dict, tod_s: float | None = None, status: tuple[int, int, int] = (0, 0, 0)) -> bytes:
    """A PHINS-standard burst: HEHDT, ATITUD, POSITI, SPEED_, HEAVE_, (TIME__), STDHRP, STDPOS, STDSPD, ALGSTS, STATUS,
    HT_STS."""
    algo1, sys1, sys2 = status
    out = sentence(f"HEHDT,{s['heading']:.3f},T")
    out += sentence(f"PIXSE,ATITUD,{s['roll']:.3f},{s['pitch']:.3f}")
    out += sentence(f"PIXSE,POSITI,{s['lat']:.8f},{s['lon']:.8f},{s['alt']:.3f}")
    out += sentence(f"PIXSE,SPEED_,{s['v_e']:.3f},{s['v_n']:.3f},{s['v_u']:.3f}")
    out += sentence("PIXSE,HEAVE_,0.000,0.000,0.000")
    if tod_s is not None:
        hh = int(tod_s // 3600)
        mm = int(tod_s % 3600 // 60)
        ss = tod_s - hh * 3600 - mm * 60
        out += sentence(f"PIXSE,TIME__,{hh:02d}{mm:02d}{ss:09.6f}")
    out += sentence("PIXSE,STDHRP,0.050,0.010,0.010")
    out += sentence("PIXSE,STDPOS,0.02,0.02,0.05")
    out += sentence("PIXSE,STDSPD,0.010,0.010,0.010")
    out += sentence(f"PIXSE,ALGSTS,{algo1:08X},00000000")
    out += sentence(f"PIXSE,STATUS,{sys1:08X},{sys2:08X}")
    out += sentence("PIXSE,HT_STS,7FFD5551")
    return out


class RovinsSim:
    """Writes Rovins output at `rate_hz` into a pty (symlink `link`) or to a UDP address."""

    def __init__(self, link: str | None = None, udp: tuple[str, int] | None = None, protocol: str = "stdbin",
                 version: int = 3, rate_hz: float = 10.0, baud: int = 115200,
                 origin: tuple[float, float, float] = (45.0, 5.0, 200.0),
                 motion: CircleMotion | StaticMotion | None = None, drift_ppm: float = 0.0, pps_utc: bool = False,
                 corrupt_every: int = 0, truth_path: str | None = None, seed: int = 0,
                 power_up_100us: int = 123456) -> None:
        self.link = link
        self.udp = udp
        self.protocol = protocol
        self.version = version
        self.period_ns = 1e9 / rate_hz
        self.baud = baud
        self.origin = origin
        self.motion = motion or CircleMotion()
        self.drift = drift_ppm * 1e-6
        self.pps_utc = pps_utc
        self.corrupt_every = corrupt_every
        self.truth_path = truth_path
        self.rng = random.Random(seed)
        self.power_up_100us = power_up_100us
        self.master = self.slave = None
        self.sock = None
        self.stats = {"sent": 0, "corrupted": 0, "overflow": 0}

    def _open(self):
        if self.link:
            self.master, self.slave = open_pty_link(self.link)
        if self.udp:
            host, port = self.udp.rsplit(":", 1)
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.dest = (host or "127.0.0.1", int(port))

    def _close(self):
        if self.link:
            try:
                os.unlink(self.link)
            except FileNotFoundError:
                pass
            for fd in (self.master, self.slave):
                if fd is not None:
                    os.close(fd)
        if self.sock:
            self.sock.close()

    def _write(self, data):
        if self.sock:
            self.sock.sendto(data, self.dest)
            return True
        try:
            return os.write(self.master, data) == len(data)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EIO):
                return False
            raise

    def sample(self, k: int, t_mono_ns: int, t_s: float) -> tuple[bytes, dict]:
        """The k-th output: its bytes and its truth row."""
        m = self.motion.at(t_s)
        lat, lon, alt = enu_to_geodetic(self.origin, m["e"], m["n"], m["u"])
        s = dict(m, lat=lat, lon=lon, alt=alt)
        for key in ("heading", "roll", "pitch", "alt"):
            s[key] = f32(s[key])
        if self.pps_utc:
            utc_ns = time.time_ns() + (t_mono_ns - time.clock_gettime_ns(time.CLOCK_MONOTONIC))
            utc_ns -= utc_ns % 100_000          # the INS stamps on its 100 us grid
            day_s = utc_ns // 1_000_000_000 // 86400 * 86400
            tod_100us = (utc_ns - day_s * 1_000_000_000) // 100_000
            validity = tod_100us
            tm = time.gmtime(day_s)
            date = (tm.tm_year, tm.tm_mon, tm.tm_mday)
            status = (ALGO1_NAVIGATION, 0, SYS2_UTC_DETECTED | SYS2_PPS_DETECTED)
            gps_ns = utc_ns - GPS_EPOCH_UNIX_S * 1_000_000_000 + 18_000_000_000
        else:
            validity = self.power_up_100us + int(k * self.period_ns * (1 + self.drift) / 100_000)
            date = None
            status = (ALGO1_NAVIGATION, SYS1_INTERNAL_TIME, 0)
            gps_ns = -1
        if self.protocol == "stdbin":
            data = encode_stdbin(self.version, k, validity, s, date=date, status=status,
                                 utc_validity=validity if self.pps_utc else None)
        else:
            data = encode_ascii(s, tod_s=validity * 1e-4 if self.pps_utc else validity * 1e-4 % 86400, status=status)
        status_txt = "ok"
        if self.corrupt_every and k % self.corrupt_every == self.corrupt_every - 1:
            b = bytearray(data)
            b[len(b) // 2] ^= 0x04
            data = bytes(b)
            status_txt = "corrupted"
        row = (k, k, t_mono_ns, validity, gps_ns, status_txt, s["heading"], s["roll"], s["pitch"], lat, lon, alt,
               m["e"], m["n"], m["u"])
        return data, row

    def run(self, duration_s: float, t_start_ns: int | None = None) -> dict:
        self._open()
        truth = open(self.truth_path, "w") if self.truth_path else None
        if truth:
            truth.write("k,counter,t_sample_ns,validity_100us,gps_ns,status,heading_deg,roll_deg,pitch_deg,"
                        "lat_deg,lon_deg,alt_m,e_m,n_m,u_m\n")
        t0 = t_start_ns or (time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 200_000_000)
        n = int(duration_s * 1e9 / self.period_ns)
        try:
            for k in range(n):
                t_sample = t0 + int(k * self.period_ns)
                data, row = self.sample(k, t_sample, (t_sample - t0) * 1e-9)
                if self.link and self.protocol == "ascii":
                    # a serial line delivers a burst sentence by sentence, each after its own wire time
                    parts = [x + b"\n" for x in data.split(b"\n") if x]
                else:
                    parts = [data]
                ok, done = True, 0
                for part in parts:
                    done += len(part)
                    wire = int(done * 10 * 1e9 / self.baud) if self.link else 0
                    self._sleep_until(t_sample + wire)
                    ok = self._write(part) and ok
                if ok:
                    self.stats["sent" if row[5] == "ok" else "corrupted"] += 1
                else:
                    self.stats["overflow"] += 1
                if truth:
                    truth.write(",".join(repr(x) if isinstance(x, float) else str(x) for x in row) + "\n")
                    truth.flush()
        finally:
            if truth:
                truth.close()
            time.sleep(0.3)
            self._close()
        return self.stats

    @staticmethod
    def _sleep_until(t_ns):
        while True:
            left = t_ns - time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            if left <= 0:
                return
            if left > 700_000:
                time.sleep((left - 500_000) * 1e-9)


def rig_commands(out_dir: str, duration_s: float, t_start_ns: int, service_path: str, url: str, seed: int = 0,
                 motion: str = "circle", motion_duration_s: float | None = None,
                 rig_yaml: str | None = None) -> tuple[tuple, tuple, str, str]:
    """For the rig orchestrator: (name, argv, wants_pty_shim) of the simulator and the service, and the truth file.
    The simulator must be started first and its pty link waited for (the returned link path)."""
    link = os.path.join(out_dir, "rovins")
    truth = os.path.join(out_dir, "rovins-truth.csv")
    sim = ("sim-rovins", [sys.executable, "-m", "rigsync.sim.rovins", "--link", link, "--truth", truth,
                          "--duration", str(duration_s), "--start-ns", str(t_start_ns), "--seed", str(seed),
                          "--motion", motion, "--origin", "45.0,5.0,200.0"]
           + (["--motion-duration", str(motion_duration_s)] if motion_duration_s else [])
           + (["--rig", rig_yaml] if rig_yaml else []), False)
    svc = ("rigsync-rovins", [service_path, "--port", link, "--lcm", url, "--origin", "45.0,5.0,200.0"], True)
    return sim, svc, link, truth


def summary_lines(log_path: str, truth_path: str | None = None, rows: int = 5) -> list[str]:
    """INS attitude beside the DMU-11 stream, from a rig log: a few instants of both, and the INS error to truth."""
    import csv

    import lcm

    import rigsync
    ins, imu = [], []
    for ev in lcm.EventLog(log_path, "r"):
        if ev.channel == "INS":
            ins.append(rigsync.ins_t.decode(ev.data))
        elif ev.channel == "IMU":
            imu.append(rigsync.imu_t.decode(ev.data))
    lines = []
    if not ins:
        return ["INS: no messages"]
    # host arrival times: t_ns changes base (host -> GPS) when the PPS time base locks
    span = (ins[-1].header.t_host_ns - ins[0].header.t_host_ns) * 1e-9
    lines.append(f"INS: {len(ins)} messages at {(len(ins) - 1) / span if span > 0 else 0:.1f} Hz "
                 f"({'Std Bin V%d' % ins[0].protocol_version if ins[0].protocol == 0 else 'PHINS ASCII'})")
    lines.append(f"  {'t s':>7} {'heading':>8} {'roll':>7} {'pitch':>7} {'E m':>7} {'N m':>7} | "
                 f"{'IMU gyro z dps':>14} {'accel z m/s2':>12}")
    t0 = ins[0].header.t_host_ns
    imu_t = [m.header.t_host_ns for m in imu]
    import bisect
    for m in ins[:: max(1, len(ins) // rows)][:rows]:
        j = min(bisect.bisect_left(imu_t, m.header.t_host_ns), len(imu) - 1) if imu else -1
        g = (f"{imu[j].gyro_rad_s[2] * 57.29578:14.3f} {imu[j].accel_m_s2[2]:12.3f}" if j >= 0
             else f"{'-':>14} {'-':>12}")
        lines.append(f"  {(m.header.t_host_ns - t0) * 1e-9:7.2f} {m.heading_deg:8.2f} {m.roll_deg:7.2f} "
                     f"{m.pitch_deg:7.2f} "
                     f"{m.p_local_enu_m[0]:7.2f} {m.p_local_enu_m[1]:7.2f} | {g}")
    if truth_path and os.path.exists(truth_path):
        by_k = {int(r["k"]): r for r in csv.DictReader(open(truth_path))}
        dh = [abs((m.heading_deg - float(by_k[m.counter]["heading_deg"]) + 180) % 360 - 180)
              for m in ins if m.counter in by_k]
        if dh:
            lines.append(f"  INS heading against the simulator's truth: max error {max(dh):.2e} deg over {len(dh)}")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rigsync.sim.rovins", description=__doc__)
    out = p.add_mutually_exclusive_group(required=True)
    out.add_argument("--link", help="symlink to create, pointing at the pty slave (serial)")
    out.add_argument("--udp", help="HOST:PORT to send one datagram per telegram or burst")
    p.add_argument("--protocol", choices=("stdbin", "ascii"), default="stdbin")
    p.add_argument("--version", type=int, choices=(2, 3, 4, 5), default=3, help="Std Bin version (default 3)")
    p.add_argument("--rate", type=float, default=10.0, help="output rate, Hz (default 10)")
    p.add_argument("--baud", type=int, default=115200, help="serial baud the pty pacing models (default 115200)")
    p.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--origin", default="45.0,5.0,200.0", help="LAT,LON,ALT of the motion's centre")
    p.add_argument("--drift-ppm", type=float, default=0.0, help="INS clock rate error, ppm")
    p.add_argument("--pps-utc", action="store_true", help="the INS has PPS and UTC: validity = UTC time of day")
    p.add_argument("--corrupt-every", type=int, default=0, help="flip a bit in every Nth output")
    p.add_argument("--truth", help="CSV side file: true instant and pose of every output")
    p.add_argument("--start-ns", type=int, help="CLOCK_MONOTONIC ns of the first output (default now + 0.2 s)")
    p.add_argument("--motion", choices=("circle", "static", "trolley", "walk"), default="circle",
                   help="trolley round a 4 m circle (default), standing still and level, or the rig's one motion "
                        "(rigsync.sim.motion: trolley, walk)")
    p.add_argument("--motion-duration", type=float, help="length of the rig's motion, s (default --duration)")
    p.add_argument("--rig", help="rig file of the run: the INS's mounting (its `ins:` section)")
    p.add_argument("--seed", type=int, default=0)
    a = p.parse_args(argv)
    origin = tuple(float(x) for x in a.origin.split(","))
    if a.motion in ("trolley", "walk"):
        motion = TrajectoryMotion(a.motion, a.motion_duration or a.duration, a.seed, a.rig)
    else:
        motion = StaticMotion() if a.motion == "static" else CircleMotion()
    sim = RovinsSim(link=a.link, udp=a.udp, protocol=a.protocol, version=a.version, rate_hz=a.rate, baud=a.baud,
                    origin=origin, motion=motion,
                    drift_ppm=a.drift_ppm, pps_utc=a.pps_utc, corrupt_every=a.corrupt_every,
                    truth_path=a.truth, seed=a.seed)
    stats = sim.run(a.duration, a.start_ns)
    print(" ".join(f"{k}={v}" for k, v in stats.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
