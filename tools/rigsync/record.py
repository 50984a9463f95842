"""rigsync record: the unattended recorder, a supervisor around the real lcm-logger.

- Names: DIR/PREFIX-YYYYmmdd-HHMMSS.lcm.NN (lcm-logger --strftime --increment: the time of each chunk's start).
- Chunks: lcm-logger --split-mb for size; for length (--chunk-minutes) a new lcm-logger is started and the old one
  stopped (SIGINT: it closes its file) once the new one has written its first bytes, so the chunks overlap by a
  few messages instead of leaving a gap.
- Disk guard: every --check-s the free space of DIR is read; below --min-free-mb lcm-logger is stopped cleanly
  (its file is closed whole) and HEALTH says so (connected 0, status "disk guard: ..."); recording resumes in a
  new file once the space is back above the guard by --resume-mb (retention or an operator freed it).
- Retention: logs older than --keep-days, and the oldest logs beyond --keep-gb in total, are deleted (never
  the file being written, only files named PREFIX-*.lcm*), before the guard is judged.
- HEALTH (1 Hz, service rigsync-recorder): events and bytes recorded (read back from the files), the messages
  missing from what was recorded by each channel's header seq (published but not recorded: `dropped`, and
  rec_lost_<CH>), free space, chunks, deletions, lcm-logger restarts.
"""
from __future__ import annotations

import glob
import os
import re
import signal
import struct
import subprocess
import time

_EVENT = struct.Struct(">IqqII")
_MAGIC = 0xEDA1DA01
_HEADER = struct.Struct(">qqqqbf")
MB = 1024 * 1024


class LogTail:
    """Reads the events a growing LCM log file gains: counts per channel, and seq gaps of rigsync messages."""

    def __init__(self, path: str, header_fps: set[bytes]) -> None:
        self.path = path
        self.pos = 0
        self.header_fps = header_fps

    def read(self, stats: "RecordStats") -> None:
        """Reads what is new; the file is open only meanwhile (a deleted log must give its space back)."""
        try:
            with open(self.path, "rb") as f:
                self._read(f, stats)
        except FileNotFoundError:
            pass

    def _read(self, f, stats: "RecordStats") -> None:
        while True:
            f.seek(self.pos)
            head = f.read(_EVENT.size)
            if len(head) < _EVENT.size:
                return
            magic, _, _, chlen, dlen = _EVENT.unpack(head)
            if magic != _MAGIC or chlen > 4096:
                stats.bad_events += 1   # not ours to repair: counted, the rest of this file is skipped
                self.pos = os.fstat(f.fileno()).st_size
                return
            end = self.pos + _EVENT.size + chlen + dlen
            if os.fstat(f.fileno()).st_size < end:
                return  # the event is still being written
            ch = f.read(chlen).decode("utf-8", "replace")
            lead = f.read(min(dlen, 8 + _HEADER.size))
            stats.event(ch, lead if lead[:8] in self.header_fps else None, dlen)
            self.pos = end

    def close(self) -> None:
        pass


class RecordStats:
    def __init__(self) -> None:
        self.events = 0
        self.bytes = 0
        self.bad_events = 0
        self.per_channel: dict[str, int] = {}
        self.last_seq: dict[str, int] = {}
        self.lost: dict[str, int] = {}

    def event(self, ch: str, lead: bytes | None, dlen: int) -> None:
        self.events += 1
        self.bytes += dlen
        self.per_channel[ch] = self.per_channel.get(ch, 0) + 1
        if lead is not None and len(lead) >= 8 + _HEADER.size and ch != "HEALTH":
            seq = _HEADER.unpack_from(lead, 8)[3]
            prev = self.last_seq.get(ch)
            if prev is not None and seq > prev + 1:
                self.lost[ch] = self.lost.get(ch, 0) + (seq - prev - 1)
            # a restart of the publisher (seq back to 0) or the overlap of two chunks (a repeat) is no loss
            if prev is None or seq > prev or seq < prev - 1000:
                self.last_seq[ch] = seq


def log_files(directory: str, prefix: str) -> list[str]:
    """The recorder's files in directory, oldest first (by modification time)."""
    files = [p for p in glob.glob(os.path.join(glob.escape(directory), glob.escape(prefix) + "-*.lcm*"))
             if re.search(r"-\d{8}-\d{6}\.lcm(\.\d+)?$", p)]
    return sorted(files, key=lambda p: (os.path.getmtime(p), p))


def free_mb(directory: str) -> float:
    st = os.statvfs(directory)
    return st.f_bavail * st.f_frsize / MB


class Recorder:
    def __init__(self, args, lcm_obj=None, types: dict | None = None) -> None:
        self.a = args
        self.lc = lcm_obj
        self.types = types or {}
        fps = set()
        for name, cls in self.types.items():
            if name not in ("header_t", "tag_detection_t", "health_t"):
                fps.add(cls._get_packed_fingerprint())
        self.header_fps = fps
        self.stats = RecordStats()
        self.proc: subprocess.Popen | None = None
        self.old: list[subprocess.Popen] = []
        self.tails: dict[str, LogTail] = {}
        self.chunk_started = 0.0
        self.guard = False
        self.guard_reason = ""
        self.chunks = 0
        self.deleted = 0
        self.restarts = 0
        self.preexisting: set[str] = set()
        self.before: set[str] = set()
        self.health_seq = 0
        self.status = "starting"
        self.next_start = 0.0

    # ---- lcm-logger
    def logger_cmd(self) -> list[str]:
        a = self.a
        cmd = [a.lcm_logger, "--quiet", f"--lcm-url={a.lcm}", "--strftime", "--increment",
               f"--flush-interval={a.flush_ms}"]
        if a.chunk_mb > 0:
            cmd.append(f"--split-mb={a.chunk_mb:g}")
        return cmd + [os.path.join(a.dir, a.prefix + "-%Y%m%d-%H%M%S.lcm")]

    def start_logger(self, now: float) -> None:
        self.before = set(log_files(self.a.dir, self.a.prefix))
        self.proc = subprocess.Popen(self.logger_cmd(), stdin=subprocess.DEVNULL)
        self.chunk_started = now
        self.chunks += 1

    def stop_logger(self, p: subprocess.Popen | None, timeout: float = 5.0) -> None:
        if p is None or p.poll() is not None:
            return
        p.send_signal(signal.SIGINT)
        try:
            p.wait(timeout)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()

    def new_file_written(self) -> bool:
        return any(os.path.getsize(f) > 0 for f in set(log_files(self.a.dir, self.a.prefix)) - self.before
                   if os.path.exists(f))

    # ---- retention and the guard
    def current_files(self) -> set[str]:
        files = log_files(self.a.dir, self.a.prefix)
        return set(files[-1:]) if (self.proc and self.proc.poll() is None) else set()

    def retention(self) -> None:
        a = self.a
        files = log_files(a.dir, a.prefix)
        keep = self.current_files() | set(files[-1:] if self.old else [])
        now = time.time()
        doomed = []
        if a.keep_days > 0:
            doomed += [f for f in files if now - os.path.getmtime(f) > a.keep_days * 86400 and f not in keep]
        if a.keep_gb > 0:
            total = sum(os.path.getsize(f) for f in files)
            for f in files:
                if total <= a.keep_gb * 1024 * MB:
                    break
                if f in keep:
                    continue
                total -= os.path.getsize(f)
                doomed.append(f)
        for f in dict.fromkeys(doomed):
            t = self.tails.pop(f, None)
            if t:
                t.read(self.stats)
                t.close()
            try:
                os.unlink(f)
                self.deleted += 1
                print(f"rigsync-recorder: retention: deleted {os.path.basename(f)}", flush=True)
            except FileNotFoundError:
                pass

    def tick(self, now: float) -> None:
        a = self.a
        self.retention()
        free = free_mb(a.dir)
        recording = self.proc is not None and self.proc.poll() is None
        if recording and free < a.min_free_mb:
            self.stop_logger(self.proc)
            self.proc = None
            self.guard = True
            self.guard_reason = (f"disk guard: recording stopped, {free:.0f} MB free < {a.min_free_mb:g} MB "
                                 f"in {a.dir}")
            print(f"rigsync-recorder: {self.guard_reason}", flush=True)
        elif self.guard and free >= a.min_free_mb + a.resume_mb:
            print(f"rigsync-recorder: disk guard: {free:.0f} MB free again: recording resumes", flush=True)
            self.guard = False
        if not self.guard:
            if self.proc is not None and self.proc.poll() is not None:
                print(f"rigsync-recorder: lcm-logger ended ({self.proc.returncode}): restarting", flush=True)
                self.restarts += 1
                self.proc = None
                self.next_start = now + 1.0
            if self.proc is None and now >= self.next_start:
                self.start_logger(now)
            elif a.chunk_minutes > 0 and now - self.chunk_started >= a.chunk_minutes * 60 and not self.old:
                # a new chunk: the new logger records before the old one stops (overlap, no gap)
                self.old.append(self.proc)
                self.start_logger(now)
        if self.old and (self.new_file_written() or now - self.chunk_started > 3.0):
            for p in self.old:
                self.stop_logger(p)
            self.old = []
        self.read_back()
        free = free_mb(a.dir)
        recording = self.proc is not None and self.proc.poll() is None
        files = log_files(a.dir, a.prefix)
        self.status = self.guard_reason if self.guard else (
            f"recording {os.path.basename(files[-1])}" if recording and files else "lcm-logger not running")
        self.free = free
        self.recording = recording

    def read_back(self) -> None:
        """Counts what the files this recorder started hold (files from before it are not read)."""
        for f in log_files(self.a.dir, self.a.prefix):
            if f in self.tails:
                continue
            if f in self.preexisting:
                continue
            self.tails[f] = LogTail(f, self.header_fps)
        for f, t in list(self.tails.items()):
            try:
                t.read(self.stats)
            except OSError:
                pass
            if not os.path.exists(f):
                del self.tails[f]

    def publish_health(self) -> None:
        if self.lc is None or "health_t" not in self.types:
            return
        import rigsync
        h = rigsync.health_t()
        h.header = rigsync.header_t()
        h.header.t_ns = h.header.t_host_ns = time.monotonic_ns()
        h.header.seq = self.health_seq
        self.health_seq += 1
        h.service = "rigsync-recorder"
        h.channel = ""
        files = log_files(self.a.dir, self.a.prefix)
        h.device = files[-1] if files else self.a.dir
        h.connected = bool(self.recording)
        h.samples = self.stats.events
        h.bytes = self.stats.bytes
        h.dropped = sum(self.stats.lost.values())
        h.errors = self.stats.bad_events
        h.status = self.status
        extra = {"free_mb": int(self.free), "min_free_mb": int(self.a.min_free_mb), "guard": int(self.guard),
                 "chunks": self.chunks, "files": len(files), "deleted_files": self.deleted,
                 "logger_restarts": self.restarts}
        for ch, n in sorted(self.stats.per_channel.items())[:24]:
            extra[f"rec_{ch}"] = n
        for ch, n in sorted(self.stats.lost.items())[:24]:
            extra[f"rec_lost_{ch}"] = n
        h.nextra = len(extra)
        h.extra_names = list(extra)
        h.extra_values = list(extra.values())
        self.lc.publish("HEALTH", h.encode())

    def run(self, stop) -> int:
        from .web.server import sd_notify
        os.makedirs(self.a.dir, exist_ok=True)
        self.preexisting = set(log_files(self.a.dir, self.a.prefix))
        self.free, self.recording = free_mb(self.a.dir), False
        print(f"rigsync-recorder: {self.a.dir}/{self.a.prefix}-DATE-TIME.lcm.NN, chunks "
              f"{self.a.chunk_mb:g} MB / {self.a.chunk_minutes:g} min, guard {self.a.min_free_mb:g} MB free, keep "
              f"{self.a.keep_days:g} days / {self.a.keep_gb:g} GB (0: no limit)", flush=True)
        last_health = 0.0
        ready = False
        try:
            while not stop.is_set():
                now = time.monotonic()
                self.tick(now)
                if not ready:
                    sd_notify("READY=1")
                    ready = True
                if now - last_health >= 1.0:
                    self.publish_health()
                    sd_notify("WATCHDOG=1")
                    last_health = now
                stop.wait(self.a.check_s)
        finally:
            sd_notify("STOPPING=1")
            for p in self.old + [self.proc]:
                self.stop_logger(p)
            self.proc, self.old = None, []
            self.read_back()
            self.recording = False
            self.status = "stopped"
            self.free = free_mb(self.a.dir)
            self.publish_health()
            for t in self.tails.values():
                t.close()
        return 0
