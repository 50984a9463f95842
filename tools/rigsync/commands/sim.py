"""`rigsync sim`: the whole rig, simulated, driving the real services and recording with lcm-logger."""
import os


def add_parser(sub):
    p = sub.add_parser("sim", help="simulate the whole rig through the real services and record a log",
                       description="Runs every sensor simulator into the real rigsync services, records the LCM "
                                   "traffic with lcm-logger, then prints counts, drops and timestamp errors "
                                   "against the simulators' truth.")
    p.add_argument("--duration", type=float, default=20.0, help="seconds of simulated rig (default 20)")
    p.add_argument("--out", help="folder for the log, truth files and process logs (default: a new temp folder)")
    p.add_argument("--lcm", default=None, help="LCM URL (default udpm://239.255.76.67:7667?ttl=0)")
    p.add_argument("--sensors", default="pps,dmu11,rovins,camera",
                   help="comma-separated sensors to simulate: pps, dmu11, rovins, camera (the camera brings the "
                        "tag front-end and the estimator with it; default all of them)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args):
    from .. import netns, paths
    from ..sim import rig
    if args.duration <= 0:
        raise ValueError("--duration must be positive")
    sensors = tuple(s.strip() for s in args.sensors.split(",") if s.strip())
    unknown = [s for s in sensors if s not in ("pps", "dmu11", "rovins", "camera")]
    if unknown:
        raise ValueError(f"--sensors: unknown sensor(s) {', '.join(unknown)} (pps, dmu11, rovins, camera)")
    if "camera" in sensors and not netns.inside():
        why = netns.available()
        if why is None:
            # GigE Vision discovery broadcasts on every interface: the whole rig runs in a private namespace
            print(netns.raise_socket_buffers(os.path.join(paths.REPO, "systemd", "rigsync-lcm.conf")))
            print("rig: running in a private network namespace (the fake GigE camera must not reach the LAN)")
            return netns.reexec()
        print(f"rig: no camera ({why})")
        sensors = tuple(s for s in sensors if s != "camera")
    out, lines, _ = rig.run(args.duration, args.out, args.lcm or rig.DEFAULT_URL, sensors, args.seed)
    print()
    print("\n".join(lines))
    print(f"\nlog: {os.path.join(out, 'rig.lcm')}  (process logs and truth files beside it)")
    return 0
