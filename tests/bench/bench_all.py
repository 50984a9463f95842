"""`make bench`: runs every bench script in tests/bench (bench_*.py) one after another and prints their figures,
each with the machine's load average before and after it (timing figures mean little without it).
`make bench BENCH="dmu11 pps"` runs only those."""
import glob
import os
import subprocess
import sys

here = os.path.dirname(os.path.abspath(__file__))
repo = os.path.dirname(os.path.dirname(here))
sys.path.insert(0, os.path.join(repo, "tools"))

# the arguments each bench runs with under `make bench` (the figures in the closing notes come from these)
ARGS = {
    "camera": ["--duration", "120", "--sweep", "15,20,25", "--recv-buf", "67108864"],
}


def load():
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} (1/5/15 min) on {os.cpu_count()} cores"


status = 0
only = sys.argv[1:]
names = [os.path.basename(s)[len("bench_"):-3] for s in sorted(glob.glob(os.path.join(here, "bench_*.py")))]
for name in names:
    if name == "all" or (only and name not in only):
        continue
    if name == "camera":
        # full frames over LCM need the appliance's socket buffers (not per network namespace: the host's)
        from rigsync import netns
        print(netns.raise_socket_buffers(os.path.join(repo, "systemd", "rigsync-lcm.conf")), flush=True)
    print(f"\n######## bench: {name} ({load()})", flush=True)
    r = subprocess.run([sys.executable, os.path.join(here, f"bench_{name}.py"), *ARGS.get(name, [])])
    print(f"######## bench {name} done, {load()}", flush=True)
    if r.returncode != 0:
        print(f"bench {name} failed with exit code {r.returncode}")
        status = 1
sys.exit(status)
