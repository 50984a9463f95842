"""`make bench`: runs every bench script in tests/bench (bench_*.py) one after another and prints their figures."""
import glob
import os
import subprocess
import sys

here = os.path.dirname(os.path.abspath(__file__))
status = 0
only = sys.argv[1:]
for script in sorted(glob.glob(os.path.join(here, "bench_*.py"))):
    name = os.path.basename(script)[len("bench_"):-3]
    if name == "all" or (only and name not in only):
        continue
    print(f"\n######## bench: {name}", flush=True)
    r = subprocess.run([sys.executable, script])
    if r.returncode != 0:
        print(f"bench {name} failed with exit code {r.returncode}")
        status = 1
sys.exit(status)
