"""`rigsync web`: the status page (rigsync-web), a read-only HTTP service fed from LCM, on a configurable address."""
from __future__ import annotations

import argparse
import os
import signal


def add_parser(subparsers: argparse._SubParsersAction) -> argparse.ArgumentParser:
    from .config import add_check_option
    from ..web.server import DEFAULT_BIND, DEFAULT_PORT
    p = subparsers.add_parser("web", help="serve the rig's status page (read-only, live from LCM)",
                              description="The status page a field crew opens in a browser: per sensor state, "
                                          "rate, drops, sync and timing sigma, PPS lock, disk and recording, the "
                                          "camera's latest frame with its tags, the fused pose. GET only.")
    p.add_argument("--bind", default=os.environ.get("RIGSYNC_WEB_ADDRESS") or DEFAULT_BIND,
                   help=f"address to listen on (default $RIGSYNC_WEB_ADDRESS or {DEFAULT_BIND}: this box only; "
                        "0.0.0.0 or :: for the crew's network)")
    p.add_argument("--port", type=int, default=int(os.environ.get("RIGSYNC_WEB_PORT") or DEFAULT_PORT),
                   help=f"TCP port (default $RIGSYNC_WEB_PORT or {DEFAULT_PORT}; 0 picks a free one)")
    p.add_argument("--lcm", default=os.environ.get("RIGSYNC_LCM_URL") or "udpm://239.255.76.67:7667?ttl=0",
                   help="LCM URL (default $RIGSYNC_LCM_URL or the rig's bus); a udpm URL without recv_buf_size= "
                        "gets --recv-buf")
    p.add_argument("--recv-buf", type=int, default=16 * 1024 * 1024,
                   help="socket buffer asked for whole camera frames, bytes (default 16 MiB)")
    p.add_argument("--log-dir", default="/var/lib/rigsync/logs", help="the recorder's folder (disk left, newest log)")
    p.add_argument("--period", type=float, default=0.25, help="seconds between two pushed states (default 0.25)")
    p.add_argument("--health-timeout", type=float, default=2.5,
                   help="a service whose HEALTH (1 Hz) is older than this many seconds is STOPPED (default 2.5)")
    add_check_option(p, "these options (address, port, LCM URL)")
    p.set_defaults(func=run)
    return p


def check(args: argparse.Namespace) -> list[str]:
    """What is wrong with the options (empty: nothing)."""
    import ipaddress

    from .config import lcm_problems
    bad = []
    try:
        ipaddress.ip_address(args.bind)
    except ValueError:
        bad.append(f"--bind '{args.bind}': not an IPv4 or IPv6 address (127.0.0.1, 0.0.0.0, ::, or one interface's)")
    if not 0 <= args.port <= 65535:
        bad.append(f"--port {args.port}: not a TCP port (0..65535)")
    return bad + lcm_problems(args.lcm)


def run(args: argparse.Namespace) -> int:
    import threading

    from ..web.server import serve
    if args.check_config:
        from .config import report_check
        # the recorder's folder comes with systemd-tmpfiles: the page says "no log" until it is there
        return report_check("rigsync-web", check(args), args.log_dir)
    if not 0 <= args.port <= 65535:
        raise ValueError(f"--port {args.port}: not a TCP port")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    return serve(args.bind, args.port, args.lcm, args.log_dir, period_s=args.period,
                 health_timeout_s=args.health_timeout, recv_buf=args.recv_buf, stop=stop)
