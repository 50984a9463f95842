"""The sync board in the simulated rig: its firmware core itself (build/bin/sb_sim_pty) behind a pty, on the rig's
true GPS time (the PPS simulator's host clock model), feeding the real rigsync-trigger."""
from __future__ import annotations

import json
import os
import time

from .. import paths


def gps_host_table(pps_truth_path: str, out_path: str, timeout_s: float = 10.0) -> str:
    """The PPS simulator's edges as 'gps_second host_true_ns' lines (what sb_sim_pty interpolates)."""
    end = time.monotonic() + timeout_s
    while not os.path.exists(pps_truth_path):
        if time.monotonic() > end:
            raise RuntimeError(f"no PPS truth {pps_truth_path}: the sync board needs the rig's PPS")
        time.sleep(0.05)
    with open(pps_truth_path) as f:
        edges = json.load(f)["edges"]
    with open(out_path, "w") as f:
        for e in edges:
            f.write(f"{e['gps_s']} {e['host_true_ns']:.1f}\n")
    return out_path


def rig_commands(out_dir: str, pps_truth_path: str, url: str, rate_hz: int = 10, exposure_us: int = 2000,
                 seed: int = 0) -> tuple[tuple, tuple, str, str]:
    """(simulator, service, link, truth) for Rig.sim_and_service: the board with mid-exposure triggers."""
    link = os.path.join(out_dir, "syncboard")
    truth = os.path.join(out_dir, "trigger-truth.txt")
    table = gps_host_table(pps_truth_path, os.path.join(out_dir, "trigger-gps-host.txt"))
    sim = ("sim-trigger", [os.path.join(paths.BUILD, "bin", "sb_sim_pty"), "--link", link, "--truth", truth,
                           "--gps-host-table", table, "--seed", str(seed + 1)], False)
    svc = ("rigsync-trigger", [paths.service("rigsync-trigger"), "--port", link, "--lcm", url, "--rate", str(rate_hz),
                               "--exposure-us", str(exposure_us), "--mid-exposure"], True)
    return sim, svc, link, truth


def read_truth(path: str) -> dict[int, int]:
    """seq -> true GPS ns of the trigger's rising edge."""
    with open(path) as f:
        return {int(w[0]): int(w[1]) for w in (line.split() for line in f) if len(w) >= 2}
