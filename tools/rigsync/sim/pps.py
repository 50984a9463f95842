"""PPS + NMEA simulator: kernel-like CLOCK_MONOTONIC edge stamps into the fifo edge source and ZDA/RMC into a pty,
with a simulated host clock error (rate + slow wander) against GPS time, and the truth in a JSON side file."""
from __future__ import annotations

import argparse
import errno
import json
import math
import os
import random
import stat
import sys
import time
from typing import Sequence

from .ptylink import open_pty_link

GPS_EPOCH_UNIX_S = 315964800
NS = 1_000_000_000


class HostClockModel:
    """Host CLOCK_MONOTONIC against GPS time: host runs fast by rate_ppm + wander_ppm * sin(2 pi t / period_s).
    Anchored so that host_ref_ns is the host stamp of GPS second gps_ref_s."""

    def __init__(self, host_ref_ns: int, gps_ref_s: int, rate_ppm: float = 30.0, wander_ppm: float = 0.2,
                 period_s: float = 1800.0) -> None:
        self.host_ref_ns = int(host_ref_ns)
        self.gps_ref_s = int(gps_ref_s)
        self.rate_ppm = float(rate_ppm)
        self.wander_ppm = float(wander_ppm)
        self.period_s = float(period_s)

    def to_dict(self) -> dict:
        return dict(host_ref_ns=self.host_ref_ns, gps_ref_s=self.gps_ref_s, rate_ppm=self.rate_ppm,
                    wander_ppm=self.wander_ppm, period_s=self.period_s)

    @classmethod
    def from_dict(cls, d: dict) -> HostClockModel:
        return cls(**d)

    def _host_offset_ns(self, t_s):
        w = self.wander_ppm * 1e-6 * self.period_s / (2 * math.pi) * (1 - math.cos(2 * math.pi * t_s / self.period_s))
        return (self.rate_ppm * 1e-6 * t_s + w) * 1e9

    def host_of_gps_ns(self, gps_ns: int) -> int:
        """Host ns of a GPS instant (ns since the GPS epoch)."""
        t_ns = gps_ns - self.gps_ref_s * NS
        return self.host_ref_ns + t_ns + self._host_offset_ns(t_ns * 1e-9)

    def _gps_since_ref_ns(self, host_ns: int) -> float:
        h = host_ns - self.host_ref_ns
        t = float(h)
        for _ in range(3):
            t -= (t + self._host_offset_ns(t * 1e-9) - h) / (1 + self.rate_ppm * 1e-6)
        return t

    def gps_of_host_ns(self, host_ns: int) -> float:
        """True GPS ns of a host CLOCK_MONOTONIC time (float, sub-ns)."""
        return self.gps_ref_s * NS + self._gps_since_ref_ns(host_ns)

    def gps_of_host_ns_int(self, host_ns: int) -> int:
        """The same as a whole number of ns: exact to the ns (a float at GPS epoch scale keeps only 256 ns)."""
        return self.gps_ref_s * NS + round(self._gps_since_ref_ns(host_ns))


def nmea(body: str) -> str:
    x = 0
    for c in body[1:]:
        x ^= ord(c)
    return f"{body}*{x:02X}\r\n"


def time_sentences(gps_s: int, leap_s: int, talker_i: int) -> tuple[str, str, str]:
    """ZDA and RMC for the UTC second of gps_s, alternating talkers."""
    utc = time.gmtime(gps_s + GPS_EPOCH_UNIX_S - leap_s)
    hms = time.strftime("%H%M%S", utc) + ".00"
    t1 = ("GP", "GN", "GL", "GA")[talker_i % 4]
    t2 = ("GN", "GP", "GA", "GL")[talker_i % 4]
    zda = nmea(f"${t1}ZDA,{hms},{utc.tm_mday:02d},{utc.tm_mon:02d},{utc.tm_year:04d},00,00")
    rmc = nmea(f"${t2}RMC,{hms},A,5130.0000,N,00007.0000,W,0.0,0.0,"
               f"{utc.tm_mday:02d}{utc.tm_mon:02d}{utc.tm_year % 100:02d},,,A")
    gga = nmea(f"${t1}GGA,{hms},5130.0000,N,00007.0000,W,1,08,0.9,45.0,M,47.0,M,,")
    return zda, rmc, gga


def pubx04(gps_s: int, leap_s: int, default: bool = False) -> str:
    """u-blox $PUBX,04 (time of day and clock): UTC time and date, UTC time of week and week, leapSec (GPS - UTC;
    'D' marks the firmware's default, before the receiver has it from the satellites)."""
    utc_s = gps_s + GPS_EPOCH_UNIX_S - leap_s
    utc = time.gmtime(utc_s)
    tow = (utc_s - GPS_EPOCH_UNIX_S) % (7 * 86400)
    wk = (utc_s - GPS_EPOCH_UNIX_S) // (7 * 86400)
    return nmea(f"$PUBX,04,{time.strftime('%H%M%S', utc)}.00,{utc.tm_mday:02d}{utc.tm_mon:02d}{utc.tm_year % 100:02d},"
                f"{tow}.00,{wk},{leap_s}{'D' if default else ''},1930035,-2660.664,43,")


def gps_s_at(host_ns: int, leap_s: int = 18) -> int:
    """The GPS second that the system clock (CLOCK_REALTIME) shows as begun at the host instant host_ns
    (CLOCK_MONOTONIC): an edge there labelled with it leaves the system clock 0..1 s ahead of GPS-labelled UTC,
    whenever the simulator starts."""
    realtime_ns = time.time_ns() + (host_ns - time.clock_gettime_ns(time.CLOCK_MONOTONIC))
    return realtime_ns // NS - GPS_EPOCH_UNIX_S + leap_s


class PpsSim:
    def __init__(self, fifo: str, link: str | None, truth_path: str | None = None, rate_ppm: float = 30.0,
                 wander_ppm: float = 0.2, period_s: float = 1800.0, jitter_ns: float = 1000.0,
                 nmea_delay_ms: tuple[float, float] = (50.0, 900.0), bad_checksum: float = 0.05,
                 missing_edges: float = 0.0, spurious_per_s: float = 0.0, lost: Sequence[tuple[float, float]] = (),
                 nmea_gaps: Sequence[tuple[float, float]] = (), leap_s: int = 18, seed: int = 0,
                 time_steps: Sequence[tuple[float, int]] = (), pubx: str | None = None) -> None:
        self.fifo = fifo
        self.link = link
        self.truth_path = truth_path
        self.rate_ppm, self.wander_ppm, self.period_s = rate_ppm, wander_ppm, period_s
        self.jitter_ns = jitter_ns
        self.nmea_delay_ms = nmea_delay_ms
        self.bad_checksum = bad_checksum
        self.missing_edges = missing_edges
        self.spurious_per_s = spurious_per_s
        self.lost = list(lost)          # (from_s, to_s) windows without edges
        self.nmea_gaps = list(nmea_gaps)
        self.leap_s = leap_s
        self.time_steps = list(time_steps)   # (from_s, step_s): from that edge on, the NMEA time is off by step_s
        self.pubx = pubx                     # None, "known" or "default": a u-blox PUBX,04 first in each second
        self.rng = random.Random(seed)
        self.stats = {"edges": 0, "spurious": 0, "sentences": 0, "bad_checksums": 0}

    def _open_fifo(self):
        if not os.path.exists(self.fifo):
            os.mkfifo(self.fifo, 0o660)
        elif not stat.S_ISFIFO(os.stat(self.fifo).st_mode):
            raise RuntimeError(f"{self.fifo} is not a named pipe")
        # read-write so that opening never blocks on the service not being there yet
        return os.open(self.fifo, os.O_RDWR | os.O_NONBLOCK)

    def _open_pty(self):
        return open_pty_link(self.link)

    @staticmethod
    def _in(windows, k):
        return any(a <= k < b for a, b in windows)

    def schedule(self, duration_s: float, start_ns: int) -> tuple:
        """The events: (release host ns, kind, payload, truth) sorted by release."""
        gps0 = gps_s_at(start_ns, self.leap_s)
        model = HostClockModel(start_ns, gps0, self.rate_ppm, self.wander_ppm, self.period_s)
        ev, edges = [], []
        for k in range(int(duration_s)):
            g = gps0 + k
            h_true = model.host_of_gps_ns(g * NS)
            stamp = int(round(h_true + self.rng.gauss(0.0, self.jitter_ns)))
            sent = not self._in(self.lost, k) and self.rng.random() >= self.missing_edges
            if sent:
                # the kernel stamps at the edge; the event reaches us tens of us later
                ev.append((stamp + 50_000, "edge", stamp))
            edges.append({"k": k, "gps_s": g, "host_true_ns": h_true, "stamp_ns": stamp, "sent": sent})
            if not self._in(self.nmea_gaps, k):
                d = self.rng.uniform(*self.nmea_delay_ms) * 1e6
                said = g + sum(int(step) for at, step in self.time_steps if k >= at)
                zda, rmc, gga = time_sentences(said, self.leap_s, k)
                batch = (zda, gga, rmc)
                if self.pubx:
                    batch = (pubx04(said, self.leap_s, self.pubx == "default"),) + batch
                for i, s in enumerate(batch):
                    if self.rng.random() < self.bad_checksum:
                        s = s[:-4] + ("00" if s[-4:-2] != "00" else "11") + "\r\n"
                        self.stats["bad_checksums"] += 1
                    ev.append((int(h_true + d) + i * 5_000_000, "nmea", s))
            if self.rng.random() < self.spurious_per_s:
                hs = int(h_true + self.rng.uniform(0.05, 0.95) * NS)
                ev.append((hs + 50_000, "spurious", hs))
        ev.sort(key=lambda e: e[0])
        return model, ev, edges

    def run(self, duration_s: float, start_ns: int | None = None) -> dict:
        start_ns = start_ns or time.clock_gettime_ns(time.CLOCK_MONOTONIC) + 500_000_000
        model, ev, edges = self.schedule(duration_s, start_ns)
        if self.truth_path:
            with open(self.truth_path + ".tmp", "w") as f:
                json.dump({"model": model.to_dict(), "leap_s": self.leap_s, "edges": edges}, f)
            os.replace(self.truth_path + ".tmp", self.truth_path)
        ffd = self._open_fifo()
        master, slave = self._open_pty()
        try:
            for t, kind, payload in ev:
                while True:
                    left = t - time.clock_gettime_ns(time.CLOCK_MONOTONIC)
                    if left <= 0:
                        break
                    time.sleep(min(left * 1e-9, 0.2))
                if kind in ("edge", "spurious"):
                    os.write(ffd, f"{payload}\n".encode())
                    self.stats["edges" if kind == "edge" else "spurious"] += 1
                else:
                    try:
                        os.write(master, payload.encode())
                        self.stats["sentences"] += 1
                    except OSError as e:
                        if e.errno not in (errno.EAGAIN, errno.EIO):
                            raise
            time.sleep(0.3)
        finally:
            os.close(ffd)
            try:
                os.unlink(self.link)
            except FileNotFoundError:
                pass
            os.close(master)
            os.close(slave)
        return self.stats


def load_truth(path: str) -> tuple[HostClockModel, dict]:
    """(HostClockModel, truth dict) from the side file."""
    with open(path) as f:
        d = json.load(f)
    return HostClockModel.from_dict(d["model"]), d


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m rigsync.sim.pps", description=__doc__)
    p.add_argument("--fifo", required=True, help="named pipe of the fifo edge source (created when missing)")
    p.add_argument("--link", required=True, help="symlink to create, pointing at the NMEA pty slave")
    p.add_argument("--truth", help="JSON side file: the host clock model and every edge")
    p.add_argument("--duration", type=float, default=20.0, help="seconds (default 20)")
    p.add_argument("--rate-ppm", type=float, default=30.0, help="host clock rate error against GPS, ppm")
    p.add_argument("--wander-ppm", type=float, default=0.2, help="amplitude of the slow rate wander, ppm")
    p.add_argument("--wander-period", type=float, default=1800.0, help="its period, s")
    p.add_argument("--jitter-ns", type=float, default=1000.0, help="edge stamp jitter (1 sigma), ns")
    p.add_argument("--nmea-delay-ms", type=float, nargs=2, default=(50.0, 900.0), metavar=("MIN", "MAX"),
                   help="NMEA arrives this long after its edge (uniform)")
    p.add_argument("--bad-checksum", type=float, default=0.05, help="fraction of sentences with a bad checksum")
    p.add_argument("--missing-edges", type=float, default=0.0, help="fraction of edges missing")
    p.add_argument("--spurious-per-s", type=float, default=0.0, help="spurious edges per second")
    p.add_argument("--lost", type=float, nargs=2, action="append", default=[], metavar=("FROM", "TO"),
                   help="no edges in this window of seconds (repeat)")
    p.add_argument("--nmea-gap", type=float, nargs=2, action="append", default=[], metavar=("FROM", "TO"),
                   help="no NMEA in this window of seconds (repeat)")
    p.add_argument("--leap-s", type=int, default=18)
    p.add_argument("--time-step", type=float, nargs=2, action="append", default=[], metavar=("FROM", "STEP"),
                   help="a faulty receiver: from this second on its NMEA time is off by STEP s (repeat)")
    p.add_argument("--pubx", choices=("known", "default"),
                   help="also send u-blox PUBX,04 first in each second, its leapSec known or the firmware default (D)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--start-ns", type=int, help="CLOCK_MONOTONIC ns of the first edge (default now + 0.5 s)")
    a = p.parse_args(argv)
    sim = PpsSim(a.fifo, a.link, a.truth, a.rate_ppm, a.wander_ppm, a.wander_period, a.jitter_ns,
                 tuple(a.nmea_delay_ms), a.bad_checksum, a.missing_edges, a.spurious_per_s,
                 [tuple(w) for w in a.lost], [tuple(w) for w in a.nmea_gap], a.leap_s, a.seed,
                 [(w[0], int(w[1])) for w in a.time_step], a.pubx)
    stats = sim.run(a.duration, a.start_ns)
    print("pps-sim: " + ", ".join(f"{k} {v}" for k, v in stats.items()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
