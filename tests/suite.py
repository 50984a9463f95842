"""`make test` and `make test-loaded`: ctest, the short fuzz pass and pytest, each run even when one before it
failed, with every step's time, the machine's load average and the total at the end; --busy N runs the suite
while N busy processes load the CPUs (always stopped at the end, whatever happens)."""
import argparse
import ctypes
import os
import signal
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
PR_SET_PDEATHSIG = 1


def load_average():
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} (1/5/15 min) on {os.cpu_count()} cores"


def _die_with_parent():
    # a busy loop must not outlive the suite, even when the suite itself is killed with SIGKILL
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def start_busy(n):
    """N processes spinning on a CPU each (plain Python loops at normal priority, like any other busy work)."""
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"], preexec_fn=_die_with_parent,
                             stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(n)]


def stop_busy(procs):
    for p in procs:
        if p.poll() is None:
            p.kill()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            print(f"suite: busy process {p.pid} did not die on SIGKILL", flush=True)


def _sigterm(signum, frame):
    raise SystemExit(128 + signum)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--build", default=os.path.join(REPO, "build"), help="the build tree (default build/)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count(), help="ctest -j (default: the number of cores)")
    ap.add_argument("--fuzz-seconds", type=int, default=4, help="seconds of libFuzzer per target (default 4)")
    ap.add_argument("--make", default=os.environ.get("MAKE", "make"), help="the make that runs `make fuzz`")
    ap.add_argument("--busy", type=int, default=0, help="busy processes to run meanwhile (default 0)")
    ap.add_argument("--workers", type=int, default=int(os.environ.get("PYTEST_WORKERS", os.cpu_count() or 1)),
                    help="pytest workers (pytest-xdist; modules that share host state are kept apart, see "
                         "tests/conftest.py); 1 runs pytest in one process (default: PYTEST_WORKERS or the cores)")
    ap.add_argument("--pytest-args", default="", help="extra pytest arguments, space separated")
    a = ap.parse_args(argv)
    signal.signal(signal.SIGTERM, _sigterm)
    workers = ["-n", str(a.workers), "--dist", "loadgroup"] if a.workers > 1 else []
    steps = [
        ("ctest", ["ctest", "--output-on-failure", "-j", str(a.jobs)], a.build),
        ("fuzz", [a.make, "--no-print-directory", "fuzz", f"FUZZ_SECONDS={a.fuzz_seconds}"], REPO),
        ("pytest", [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *workers, "--durations=15", "-rs",
                    *a.pytest_args.split(),
                    os.path.join(REPO, "tests")], REPO),
    ]
    results = []
    busy = []
    t0 = time.monotonic()
    try:
        print(f"suite: start, {load_average()}", flush=True)
        if a.busy > 0:
            busy = start_busy(a.busy)
            print(f"suite: {a.busy} busy processes running (pids {' '.join(str(p.pid) for p in busy)})", flush=True)
        for name, cmd, cwd in steps:
            print(f"\n######## {name}: {' '.join(cmd)}", flush=True)
            s0 = time.monotonic()
            rc = subprocess.call(cmd, cwd=cwd)
            results.append((name, rc, time.monotonic() - s0, load_average()))
    finally:
        stop_busy(busy)
        total = time.monotonic() - t0
        print("\n######## suite summary" + (f" (with {a.busy} busy processes)" if a.busy else ""), flush=True)
        for name, rc, secs, load in results:
            print(f"  {name:<7} {'passed' if rc == 0 else f'FAILED (exit {rc})':<16} {secs:7.1f} s   {load}")
        for name, _, _ in steps[len(results):]:
            print(f"  {name:<7} not run")
        print(f"  total   {total:.1f} s ({total / 60:.1f} min), {load_average()}", flush=True)
    return 0 if results and all(rc == 0 for _, rc, _, _ in results) and len(results) == len(steps) else 1


if __name__ == "__main__":
    sys.exit(main())
