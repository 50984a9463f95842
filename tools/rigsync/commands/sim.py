"""`rigsync sim`: the whole rig, simulated, driving the real services and recording with lcm-logger."""
from __future__ import annotations

import argparse
import os

from ..sim import sensors as registry


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulate the whole rig through the real services and record a log",
                       description="Runs every sensor simulator into the real rigsync services, records the LCM "
                                   "traffic with lcm-logger, then prints counts, drops and timestamp errors "
                                   "against the simulators' truth.")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of simulated rig (default 20)")
    p.add_argument("--out", help="folder for the log, truth files and process logs (default: "
                                 "rigsync-sim-USER-YYYYmmdd-HHMMSS in the temp folder), owned by the user who ran sudo")
    p.add_argument("--lcm", default=None, help="LCM URL (default udpm://239.255.76.67:7667?ttl=0)")
    p.add_argument("--sensors", default=",".join(registry.defaults()),
                   help="comma-separated sensors to simulate (default: %(default)s): " +
                        "; ".join(f"{s.name}: {s.what}" for s in registry.SENSORS))
    p.add_argument("--motion", default="trolley", choices=("trolley", "walk", "static"),
                   help="the rig's one motion driving every simulator (default trolley: pushed round an 8 m circle "
                        "among four tag boards, with stops and camera outages; walk: hand-held; static: standing)")
    p.add_argument("--seed", type=int, default=0, help="random seed of every simulator")
    p.set_defaults(func=run)


def default_out() -> str:
    """A named folder for this run in the temp folder: rigsync-sim-USER-YYYYmmdd-HHMMSS."""
    import getpass
    import tempfile
    import time
    user = os.environ.get("SUDO_USER") or getpass.getuser()
    return os.path.join(tempfile.gettempdir(), f"rigsync-sim-{user}-{time.strftime('%Y%m%d-%H%M%S')}")


def run(args: argparse.Namespace) -> int:
    from .. import netns, paths
    from ..sim import rig
    if args.duration <= 0:
        raise ValueError("--duration must be positive")
    sensors = registry.parse(args.sensors)
    out = os.path.abspath(args.out or default_out())
    os.makedirs(out, exist_ok=True)
    os.chmod(out, 0o755)
    netns_only = [s for s in sensors if registry.get(s).needs_netns]
    try:
        if netns_only and not netns.inside():
            why = netns.available()
            if why is None:
                # GigE Vision discovery broadcasts on every interface: the whole rig runs in a private namespace;
                # the socket buffers are the host's (not per namespace): raised for the run, then put back
                with netns.socket_buffers(os.path.join(paths.REPO, "systemd", "rigsync-lcm.conf")) as note:
                    print(note, flush=True)
                    print("rig: running in a private network namespace (the fake GigE camera must not reach the LAN)",
                          flush=True)
                    return netns.reexec(extra=("--out", out))
            print(f"rig: no {', '.join(netns_only)} ({why})")
            sensors = tuple(s for s in sensors if s not in netns_only)
        out, lines, _ = rig.run(args.duration, out, args.lcm or rig.DEFAULT_URL, sensors, args.seed,
                                motion=None if args.motion == "static" else args.motion)
        print()
        print("\n".join(lines))
        print(f"\nlog: {os.path.join(out, 'rig.lcm')}  (process logs and truth files beside it)")
        return 0
    finally:
        if not netns.inside():
            netns.give_to_invoker(out)
