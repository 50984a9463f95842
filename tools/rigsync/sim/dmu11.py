"""DMU-11 simulator: real 68-byte frames at 200 Hz into a pseudo-terminal, with clock drift, USB-like delays,
corruption and unplugs, and the true instant of every sample (CLOCK_MONOTONIC) in a side file."""
from __future__ import annotations

import argparse
import errno
import math
import os
import random
import struct
import sys
import time
from typing import Sequence

from .ptylink import close_pty_link, open_pty_link

FRAME_BYTES = 68
HEADER = 0x55AA
G = 9.80665


def encode_frame(counter: int, rate_dps: Sequence[float], accel_g: Sequence[float], dtheta_deg: Sequence[float],
                 dvel_m_s: Sequence[float], aux_v: float = 5.0, temp_c: float = 30.0, startup: int = 0,
                 operation: int = 0, bit: int = 0) -> bytes:
    """One DMU-11 frame (34 big-endian words, checksum makes all words sum to 0 mod 65536)."""
    body = struct.pack(
        ">HH" + "ff" * 3 + "ff" + "ff" * 3 + "HHH",
        HEADER, counter & 0xFFFF,
        rate_dps[0], accel_g[0], rate_dps[1], accel_g[1], rate_dps[2], accel_g[2],
        aux_v, temp_c,
        dtheta_deg[0], dvel_m_s[0], dtheta_deg[1], dvel_m_s[1], dtheta_deg[2], dvel_m_s[2],
        startup, operation, bit)
    words = struct.unpack(">33H", body)
    checksum = (-sum(words)) & 0xFFFF
    return body + struct.pack(">H", checksum)


def f32(x: float) -> float:
    return struct.unpack(">f", struct.pack(">f", x))[0]


class StaticMotion:
    """A rig standing still, seeded noise. Default: level, body z down (specific force -1 g on z), no Earth rate.
    With q_site_from_body (w, x, y, z; site ENU) the specific force and the Earth rate at lat_deg follow that
    attitude, so that an estimator fed with it sees a rig consistent with a camera pose."""

    def __init__(self, seed: int = 0, gyro_noise_dps: float = 0.01, accel_noise_g: float = 0.0005,
                 q_site_from_body: Sequence[float] | None = None, lat_deg: float | None = None) -> None:
        self.rng = random.Random(seed)
        self.gn = gyro_noise_dps
        self.an = accel_noise_g
        if q_site_from_body is None:
            self.f_g = (0.0, 0.0, -1.0)
            self.w_dps = (0.0, 0.0, 0.0)
        else:
            w, x, y, z = q_site_from_body
            n = math.sqrt(w * w + x * x + y * y + z * z)
            w, x, y, z = w / n, x / n, y / n, z / n
            # rows of R_site_from_body; body vectors are R^T times site vectors
            R = ((1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
                 (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
                 (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)))
            to_body = lambda v: tuple(sum(R[r][c] * v[r] for r in range(3)) for c in range(3))
            self.f_g = to_body((0.0, 0.0, 1.0))          # specific force: up, 1 g
            lat = math.radians(lat_deg or 0.0)
            omega_dps = math.degrees(7.2921150e-5)
            self.w_dps = to_body((0.0, omega_dps * math.cos(lat), omega_dps * math.sin(lat)))

    def sample(self, t_s: float, dt_s: float) -> tuple[list[float], list[float]]:
        r = [self.w_dps[i] + self.rng.gauss(0.0, self.gn) for i in range(3)]
        a = [self.f_g[i] + self.rng.gauss(0.0, self.an) for i in range(3)]
        return r, a


class TrajectoryMotion:
    """The rig's one motion (rigsync.sim.motion): each sample's rate and specific force are the means over its
    interval of the true inertial rate and specific force in the IMU's axes (so the increments the frame carries,
    rate x dt, are the motion's), with DMU-11-class errors (imu_model.ImuErrors: turn-on biases, scale factors,
    angle and velocity random walk)."""

    def __init__(self, name: str, duration_s: float, seed: int = 0, rig_yaml: str | None = None,
                 lat_deg: float = 45.0, alt_m: float = 200.0) -> None:
        import numpy as np

        from . import imu_model, motion
        self.np = np
        self.m = motion.from_args(name, duration_s, seed, rig_yaml)
        self.cw, self.cf = self.m.imu_integrals(lat_deg, alt_m)
        e = imu_model.ImuErrors()
        rng = np.random.default_rng([seed, 41])
        d2r = math.pi / 180.0
        self.bg = rng.standard_normal(3) * e.gyro_turn_on_deg_h * d2r / 3600.0
        self.ba = rng.standard_normal(3) * e.accel_turn_on_mg * 1e-3 * G
        self.sg = 1.0 + rng.standard_normal(3) * e.scale_ppm * 1e-6
        self.sa = 1.0 + rng.standard_normal(3) * e.scale_ppm * 1e-6
        self.arw = e.arw_deg_sqrt_h * d2r / 60.0
        self.vrw = e.vrw_m_s_sqrt_h / 60.0
        self.rng = rng

    def _cum(self, c, t):
        t = min(max(t, 0.0), self.m.t_s[-1])
        return self.np.array([self.np.interp(t, self.m.t_s, c[:, i]) for i in range(3)])

    def sample(self, t_s: float, dt_s: float) -> tuple[list[float], list[float]]:
        np = self.np
        w = (self._cum(self.cw, t_s) - self._cum(self.cw, t_s - dt_s)) / dt_s
        f = (self._cum(self.cf, t_s) - self._cum(self.cf, t_s - dt_s)) / dt_s
        w = self.sg * w + self.bg + self.rng.standard_normal(3) * self.arw / math.sqrt(dt_s)
        f = self.sa * f + self.ba + self.rng.standard_normal(3) * self.vrw / math.sqrt(dt_s)
        return [float(x) for x in np.degrees(w)], [float(x) / G for x in f]


class DelayModel:
    """Host-side delivery delay after the last byte left the wire: a floor, scheduler jitter,
    USB latency-timer holds (up to 16 ms) and a rare heavy tail (up to 20 ms)."""

    def __init__(self, seed: int = 0, kind: str = "usb", floor_us: float = 0.0, jitter_us: float = 100.0,
                 hold_prob: float = 0.3, hold_max_ms: float = 16.0, tail_prob: float = 0.01) -> None:
        self.rng = random.Random(seed + 1000)
        self.kind = kind
        self.floor_us = floor_us
        self.jitter_us = jitter_us
        self.hold_prob = hold_prob
        self.hold_max_ms = hold_max_ms
        self.tail_prob = tail_prob

    def delay_ns(self) -> int:
        if self.kind == "none":
            return 0
        d = self.floor_us * 1e3 + self.rng.expovariate(1.0 / (self.jitter_us * 1e3))
        if self.kind == "usb":
            if self.rng.random() < self.hold_prob:
                d += self.rng.random() * self.hold_max_ms * 1e6
            if self.rng.random() < self.tail_prob:
                d += min(20e6, 1e6 / (1.0 - self.rng.random()) ** (1 / 1.2))
        return int(d)


class Dmu11Sim:
    """Writes DMU-11 frames into a pty whose slave is reachable through the symlink `link`."""

    def __init__(self, link: str, truth_path: str | None = None, rate_hz: float = 200.0, baud: int = 460800,
                 drift_ppm: float = 0.0, delay: DelayModel | None = None, motion: StaticMotion | None = None,
                 corrupt_rate: float = 0.0, unplug_at: Sequence[float] = (), unplug_for_s: float = 1.0, seed: int = 0,
                 start_counter: int = 0, reset_at: Sequence[float] = (), rate_x: float = 1.0,
                 rate_x_at_s: float = 0.0, rate_x_for_s: float = 0.0, stall_at_s: float | None = None,
                 stall_for_s: float = 0.5, fifo_frames: int = 32) -> None:
        self.link = link
        # a host stall: from stall_at_s for stall_for_s nothing is read; the adapter's FIFO keeps the first
        # fifo_frames frames of it (released in one burst when the host reads again), the rest are lost
        self.stall_at_s = stall_at_s
        self.stall_for_s = stall_for_s
        self.fifo_frames = fifo_frames
        # a faulty device: from rate_x_at_s for rate_x_for_s it sends rate_x times as many frames, one count each
        self.rate_x = rate_x
        self.rate_x_at_s = rate_x_at_s
        self.rate_x_for_s = rate_x_for_s if rate_x != 1.0 else 0.0
        self.truth_path = truth_path
        self.period_ns = 1e9 / rate_hz * (1.0 + drift_ppm * 1e-6)
        self.wire_ns = int(FRAME_BYTES * 10 * 1e9 / baud)
        self.delay = delay or DelayModel(seed)
        self.motion = motion or StaticMotion(seed)
        self.corrupt_rate = corrupt_rate
        self.unplug_at = sorted(unplug_at)
        self.unplug_for_s = unplug_for_s
        self.reset_at = sorted(reset_at)
        self.rng = random.Random(seed + 2000)
        self.counter0 = start_counter
        self.master = None
        self.slave = None
        self.stats = {"sent": 0, "corrupted": 0, "unplugged": 0, "overflow": 0, "unplugs": 0, "fifo_lost": 0,
                      "not_started": 0}

    # --- the pty ---
    def _plug(self):
        self.master, self.slave = open_pty_link(self.link)

    def _unplug(self):
        close_pty_link(self.link, self.master, self.slave)
        self.master = self.slave = None
        self.stats["unplugs"] += 1

    def _write(self, data):
        try:
            n = os.write(self.master, data)
            return n == len(data)
        except OSError as e:
            if e.errno in (errno.EAGAIN, errno.EIO):
                return False
            raise

    def _corrupt(self, frame):
        kind = self.rng.choice(("flip", "garbage", "truncate"))
        if kind == "flip":
            b = bytearray(frame)
            i = self.rng.randrange(2, FRAME_BYTES)
            b[i] ^= 1 << self.rng.randrange(8)
            return bytes(b), "flipped"
        if kind == "garbage":
            # garbage without 0x55 cannot fake a header, so the frame after it is kept for sure
            g = bytes(self.rng.choice([x for x in range(256) if x != 0x55]) for _ in range(self.rng.randrange(1, 40)))
            return g + frame, "garbage_before"
        return frame[: self.rng.randrange(4, FRAME_BYTES - 4)], "truncated"

    def _sample_offset_ns(self, k: int) -> int:
        """Time of sample k after the first, ns: the nominal period, rate_x times faster inside the fault window."""
        if not self.rate_x_for_s:
            return int(k * self.period_ns)
        ka = math.ceil(self.rate_x_at_s * 1e9 / self.period_ns)
        fast = self.period_ns / self.rate_x
        kb = ka + math.ceil(self.rate_x_for_s * 1e9 / fast)
        if k <= ka:
            return int(k * self.period_ns)
        if k <= kb:
            return int(ka * self.period_ns + (k - ka) * fast)
        return int(ka * self.period_ns + (kb - ka) * fast + (k - kb) * self.period_ns)

    def run(self, duration_s: float, t_start_ns: int | None = None) -> dict:
        """Runs for duration_s; every sample's true instant goes to the truth file. Returns the stats."""
        self._plug()
        truth = open(self.truth_path, "w") if self.truth_path else None
        if truth:
            truth.write("k,counter,t_sample_ns,t_release_ns,status,rate_x_dps,rate_y_dps,rate_z_dps,"
                        "accel_x_g,accel_y_g,accel_z_g\n")
        t0 = t_start_ns or (time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 200_000_000)
        n = int(duration_s * 1e9 / self.period_ns)
        if self.rate_x_for_s:
            while self._sample_offset_ns(n) < duration_s * 1e9:
                n += 1
        last_release = 0
        unplug = list(self.unplug_at)
        resets = list(self.reset_at)
        plugged_again_at = None
        counter = self.counter0
        stall_kept = 0
        pending = []   # (release_ns, bytes)
        dt = self.period_ns * 1e-9
        # a simulator that starts late (its imports and the motion took longer than the rig's lead on a busy box)
        # must not catch up in one burst: a device never writes the past. The samples whose release would already
        # be over are "not_started" (the device was not yet plugged in), in the truth file but never sent.
        sending_from = time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 20_000_000
        try:
            for k in range(n):
                t_sample = t0 + self._sample_offset_ns(k)
                t_s = (t_sample - t0) * 1e-9
                if resets and t_s >= resets[0]:
                    resets.pop(0)
                    counter = 0
                r, a = self.motion.sample(t_s, dt)
                r = [f32(x) for x in r]
                a = [f32(x) for x in a]
                frame = encode_frame(counter, r, a, [x * dt for x in r], [x * G * dt for x in a])
                status = "ok"
                if self.corrupt_rate and self.rng.random() < self.corrupt_rate:
                    frame, status = self._corrupt(frame)
                    self.stats["corrupted"] += 1
                release = max(t_sample + self.wire_ns + self.delay.delay_ns(), last_release)
                if self.stall_at_s is not None and self.stall_at_s <= t_s < self.stall_at_s + self.stall_for_s:
                    stall_end = t0 + int((self.stall_at_s + self.stall_for_s) * 1e9)
                    if stall_kept < self.fifo_frames and status == "ok":
                        release = max(release, stall_end)
                        stall_kept += 1
                    elif status == "ok":
                        status = "fifo_lost"
                        self.stats["fifo_lost"] += 1
                last_release = release
                if release < sending_from:
                    status = "not_started"
                    self.stats["not_started"] += 1
                # unplug windows
                if unplug and t_s >= unplug[0]:
                    self._flush(pending)
                    pending = []
                    unplug.pop(0)
                    self._unplug()
                    plugged_again_at = t_s + self.unplug_for_s
                if plugged_again_at is not None:
                    if t_s < plugged_again_at:
                        status = "unplugged"
                        self.stats["unplugged"] += 1
                    else:
                        self._plug()
                        plugged_again_at = None
                if status not in ("unplugged", "fifo_lost", "not_started"):
                    pending.append((release, frame, status))
                if truth:
                    truth.write(f"{k},{counter},{t_sample},{release},{status},{r[0]!r},{r[1]!r},{r[2]!r},"
                                f"{a[0]!r},{a[1]!r},{a[2]!r}\n")
                counter = (counter + 1) & 0xFFFF
                # write out everything due before the next sample's release could be
                next_sample = t0 + self._sample_offset_ns(k + 1)
                while pending and pending[0][0] <= next_sample + self.wire_ns:
                    pending = self._release_due(pending)
            self._flush(pending)
        finally:
            if truth:
                truth.close()
        time.sleep(0.3)
        self._unplug()
        return self.stats

    def _sleep_until(self, t_ns):
        while True:
            now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            left = t_ns - now
            if left <= 0:
                return
            if left > 700_000:
                time.sleep((left - 500_000) * 1e-9)
            # spin the last half millisecond: sleep() overshoots by tens of us

    def _release_due(self, pending):
        """Waits for the first pending release and writes every frame due then in one burst."""
        t = pending[0][0]
        self._sleep_until(t)
        now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        burst = b""
        i = 0
        while i < len(pending) and pending[i][0] <= now:
            burst += pending[i][1]
            if pending[i][2] == "ok":
                self.stats["sent"] += 1
            i += 1
        if self.master is not None and burst and not self._write(burst):
            self.stats["overflow"] += 1
        return pending[i:]

    def _flush(self, pending):
        while pending:
            pending = self._release_due(pending)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rigsync.sim.dmu11", description=__doc__)
    p.add_argument("--link", required=True, help="symlink to create, pointing at the pty slave")
    p.add_argument("--truth", help="CSV side file with the true instant of every sample")
    p.add_argument("--duration", type=float, default=10.0, help="seconds (default 10)")
    p.add_argument("--drift-ppm", type=float, default=0.0, help="device clock rate error, ppm")
    p.add_argument("--delay", choices=("usb", "jitter", "none"), default="usb", help="host delivery delay model")
    p.add_argument("--corrupt-rate", type=float, default=0.0, help="fraction of frames corrupted")
    p.add_argument("--unplug-at", type=float, action="append", default=[], help="unplug at this second (repeat)")
    p.add_argument("--unplug-for", type=float, default=1.0, help="seconds each unplug lasts")
    p.add_argument("--start-counter", type=int, default=0, help="first message counter (to test wraps)")
    p.add_argument("--reset-at", type=float, action="append", default=[],
                   help="the device restarts its counter from 0 at this second (repeat)")
    p.add_argument("--rate-x", type=float, default=1.0,
                   help="a faulty device: sends this many times its nominal rate (one count per frame) ...")
    p.add_argument("--rate-x-at", type=float, default=0.0, help="... from this second ...")
    p.add_argument("--rate-x-for", type=float, default=0.0, help="... for this many seconds")
    p.add_argument("--stall-at", type=float, default=None,
                   help="a host stall from this second: nothing is read for --stall-for s; the adapter's FIFO keeps "
                        "the first --fifo-frames frames of it (one burst when the host reads again), the rest are lost")
    p.add_argument("--stall-for", type=float, default=0.5, help="seconds the stall lasts (default 0.5)")
    p.add_argument("--fifo-frames", type=int, default=32, help="frames the adapter's FIFO holds (default 32)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start-ns", type=int, help="CLOCK_MONOTONIC ns of the first sample (default now + 0.2 s)")
    p.add_argument("--attitude", help="W,X,Y,Z: q_site_from_body of the standing rig (site ENU; default level, z down)")
    p.add_argument("--lat", type=float, default=None, help="site latitude for the Earth rate, deg (with --attitude)")
    p.add_argument("--motion", help="the rig's motion (rigsync.sim.motion preset: trolley, walk) instead of standing")
    p.add_argument("--motion-duration", type=float, help="length of the motion, s (default --duration)")
    p.add_argument("--rig", help="rig file of the run (the IMU is the body frame; read for the site and mounting)")
    p.add_argument("--realtime", action="store_true",
                   help="run under SCHED_FIFO (root) so that a loaded machine does not delay the writes")
    a = p.parse_args(argv)
    if a.realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(20))
        except (PermissionError, OSError) as e:
            print(f"dmu11-sim: --realtime not granted ({e}); running at normal priority", file=sys.stderr)
    q = None
    if a.attitude:
        try:
            q = tuple(float(v) for v in a.attitude.split(","))
        except ValueError:
            q = ()
        if len(q) != 4:
            p.error(f"--attitude: '{a.attitude}' is not W,X,Y,Z")
    if a.motion:
        mo = TrajectoryMotion(a.motion, a.motion_duration or a.duration, a.seed, a.rig, lat_deg=a.lat or 45.0)
    else:
        mo = StaticMotion(a.seed, q_site_from_body=q, lat_deg=a.lat)
    sim = Dmu11Sim(a.link, a.truth, drift_ppm=a.drift_ppm, delay=DelayModel(a.seed, kind=a.delay), motion=mo,
                   corrupt_rate=a.corrupt_rate, unplug_at=a.unplug_at, unplug_for_s=a.unplug_for,
                   seed=a.seed, start_counter=a.start_counter, reset_at=a.reset_at,
                   rate_x=a.rate_x, rate_x_at_s=a.rate_x_at, rate_x_for_s=a.rate_x_for, stall_at_s=a.stall_at,
                   stall_for_s=a.stall_for, fifo_frames=a.fifo_frames)
    stats = sim.run(a.duration, a.start_ns)
    print("dmu11-sim: " + ", ".join(f"{k} {v}" for k, v in stats.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
