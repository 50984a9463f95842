"""Starting and stopping the real processes of a simulated rig (and of the tests): one stop, one wait."""
import os
import signal
import subprocess
import time


def stop_process(proc, sig=signal.SIGINT, timeout=5.0):
    """Asks a process to stop with `sig`, kills it after `timeout` s; returns its exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    return proc.returncode


def wait_path(path, timeout=5.0):
    """True once `path` exists (a symlink counts, even dangling), False after `timeout` s."""
    end = time.time() + timeout
    while time.time() < end:
        if os.path.lexists(path):
            return True
        time.sleep(0.02)
    return False
