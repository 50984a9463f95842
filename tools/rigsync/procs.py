"""Starting and stopping the real processes of a simulated rig (and of the tests): one stop, one wait."""
from __future__ import annotations

import os
import signal
import subprocess
import time


def stop_process(proc: subprocess.Popen | None, sig: int = signal.SIGINT, timeout: float = 5.0) -> int | None:
    """Asks a process to stop with `sig`, kills it after `timeout` s; returns its exit code (None for no process).

    The one way tests, benches and tools stop what they started."""
    if proc is None:
        return None
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def wait_path(path: str, timeout: float = 5.0) -> bool:
    """True once `path` exists (a symlink counts, even dangling), False after `timeout` s."""
    end = time.time() + timeout
    while time.time() < end:
        if os.path.lexists(path):
            return True
        time.sleep(0.02)
    return False
