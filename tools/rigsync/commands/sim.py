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
    p.add_argument("--sensors", default="pps,dmu11,rovins",
                   help="comma-separated sensors to simulate: pps, dmu11, rovins (default all of them)")
    p.add_argument("--seed", type=int, default=0)
    p.set_defaults(func=run)


def run(args):
    from ..sim import rig
    if args.duration <= 0:
        raise ValueError("--duration must be positive")
    sensors = tuple(s.strip() for s in args.sensors.split(",") if s.strip())
    out, lines, _ = rig.run(args.duration, args.out, args.lcm or rig.DEFAULT_URL, sensors, args.seed)
    print()
    print("\n".join(lines))
    print(f"\nlog: {os.path.join(out, 'rig.lcm')}  (process logs and truth files beside it)")
    return 0
