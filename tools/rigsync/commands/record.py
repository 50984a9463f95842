"""`rigsync record`: the unattended recorder (rigsync-recorder.service): lcm-logger supervised, in time-stamped
chunks, with a disk guard and retention rules, reporting on HEALTH."""
from __future__ import annotations

import argparse
import os
import signal


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from .config import add_check_option
    p = subparsers.add_parser("record", help="record the bus unattended: chunks, disk guard, retention, HEALTH",
                              description="Runs the real lcm-logger into DIR/PREFIX-YYYYmmdd-HHMMSS.lcm.NN, in chunks "
                                          "of --chunk-mb and/or --chunk-minutes; stops it cleanly when DIR has less "
                                          "than --min-free-mb free (HEALTH says so) and resumes when space is back; "
                                          "deletes the oldest logs beyond --keep-days / --keep-gb.")
    p.add_argument("--dir", default="/var/lib/rigsync/logs", help="folder of the logs (default /var/lib/rigsync/logs)")
    p.add_argument("--prefix", default="rig", help="log name prefix (default rig)")
    p.add_argument("--lcm", default=os.environ.get("RIGSYNC_LCM_URL") or "udpm://239.255.76.67:7667?ttl=0",
                   help="LCM URL to record (default $RIGSYNC_LCM_URL or the rig's bus)")
    p.add_argument("--lcm-logger", default=None, help="the lcm-logger binary (default: the one beside the package)")
    p.add_argument("--chunk-mb", type=float, default=1024, help="a new file after this many MB (0: no size limit)")
    p.add_argument("--chunk-minutes", type=float, default=60, help="a new file after this many minutes (0: never)")
    p.add_argument("--min-free-mb", type=float, default=2048,
                   help="stop recording cleanly below this much free space in DIR, MB (default 2048; give it more "
                        "than --check-s seconds of the bus's rate)")
    p.add_argument("--resume-mb", type=float, default=256,
                   help="resume once the free space is this much above the guard, MB (default 256)")
    p.add_argument("--keep-days", type=float, default=0, help="delete logs older than this (0: keep all)")
    p.add_argument("--keep-gb", type=float, default=0, help="delete the oldest logs beyond this total (0: no limit)")
    p.add_argument("--check-s", type=float, default=0.5, help="seconds between two disk checks (default 0.5)")
    p.add_argument("--flush-ms", type=int, default=100, help="lcm-logger's --flush-interval (default 100)")
    add_check_option(p, "these options, lcm-logger and the LCM URL")
    p.set_defaults(func=run)
    return p


def problems(a: argparse.Namespace) -> list[str]:
    from .config import lcm_problems
    bad = []
    for name in ("chunk_mb", "chunk_minutes", "min_free_mb", "resume_mb", "keep_days", "keep_gb"):
        if not getattr(a, name) >= 0:
            bad.append(f"--{name.replace('_', '-')} {getattr(a, name)}: must be >= 0")
    if not a.check_s > 0:
        bad.append(f"--check-s {a.check_s}: must be > 0")
    if a.chunk_mb == 0 and a.chunk_minutes == 0:
        bad.append("--chunk-mb 0 and --chunk-minutes 0: one file for ever (give one of them)")
    if a.keep_gb and a.keep_gb * 1024 < 2 * a.chunk_mb:
        bad.append(f"--keep-gb {a.keep_gb:g}: less than two chunks of --chunk-mb {a.chunk_mb:g}")
    if not a.prefix or "/" in a.prefix or "%" in a.prefix:
        bad.append(f"--prefix '{a.prefix}': a plain name is needed")
    if not (os.path.isfile(a.lcm_logger) and os.access(a.lcm_logger, os.X_OK)):
        bad.append(f"--lcm-logger {a.lcm_logger}: not an executable file")
    return bad + lcm_problems(a.lcm)


def default_logger() -> str:
    from .. import paths
    here = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    beside = os.path.join(os.path.dirname(here), "lcm-logger")  # PREFIX/lib/rigsync/{python,lcm-logger}
    if os.path.isfile(beside):
        return beside
    return paths.lcm_logger()


def run(a: argparse.Namespace) -> int:
    import threading
    if a.lcm_logger is None:
        a.lcm_logger = default_logger()
    bad = problems(a)
    if a.check_config or bad:
        from .config import report_check
        return report_check("rigsync-recorder", bad, a.dir)
    import lcm

    import rigsync

    from ..record import Recorder
    rigsync.require_types()
    types = {n: getattr(rigsync, n) for n in rigsync.LCM_TYPE_NAMES}
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    return Recorder(a, lcm.LCM(a.lcm), types).run(stop)
