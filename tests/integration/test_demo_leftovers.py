"""`make demo` / `rigsync sim` leave nothing behind: host sysctls put back, one named folder owned by the sudo user."""
import os
import signal
import subprocess
import sys
import time

import pytest

from rigsync import netns, paths

CONF = os.path.join(paths.REPO, "systemd", "rigsync-lcm.conf")
LOW = {"rmem_max": 4194304, "rmem_default": 212992, "wmem_max": 212992, "netdev_max_backlog": 1000}


def fake_sysctl(tmp_path):
    d = tmp_path / "sys"
    (d / "net" / "core").mkdir(parents=True)
    for k, v in LOW.items():
        (d / "net" / "core" / k).write_text(f"{v}\n")
    return d


def values(d):
    return {k: int((d / "net" / "core" / k).read_text()) for k in LOW}


@pytest.fixture
def root_only():
    if os.geteuid() != 0:
        pytest.skip("the socket buffers are only raised as root")


def test_socket_buffers_are_raised_for_the_run_and_put_back(tmp_path, root_only):
    d = fake_sysctl(tmp_path)
    with netns.socket_buffers(CONF, str(d)) as note:
        inside = values(d)
    assert inside == {"rmem_max": 67108864, "rmem_default": 16777216, "wmem_max": 16777216,
                      "netdev_max_backlog": 10000}, note
    assert "rmem_max 4194304 -> 67108864" in note
    assert values(d) == LOW
    # an error inside the run puts them back too; a value already higher is never lowered
    (d / "net" / "core" / "rmem_max").write_text("134217728\n")
    with pytest.raises(RuntimeError), netns.socket_buffers(CONF, str(d)):
        assert values(d)["rmem_default"] == 16777216
        raise RuntimeError("the rig failed")
    assert values(d) == dict(LOW, rmem_max=134217728)


def test_socket_buffers_are_put_back_when_the_run_is_terminated(tmp_path, root_only):
    d = fake_sysctl(tmp_path)
    code = ("import sys, time; from rigsync import netns\n"
            f"with netns.socket_buffers({CONF!r}, {str(d)!r}):\n"
            "    print('in', flush=True); time.sleep(60)\n")
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "in"
    assert values(d)["rmem_max"] == 67108864
    p.send_signal(signal.SIGTERM)
    p.wait(timeout=10)
    assert p.returncode == 128 + signal.SIGTERM
    assert values(d) == LOW


def test_sim_leaves_one_named_folder_owned_by_the_sudo_user_and_the_host_sysctls_as_they_were(tmp_path):
    why = netns.available()
    if why is not None or os.geteuid() != 0:
        pytest.skip(f"the simulated rig with its camera needs a network namespace as root ({why})")
    tmp = tmp_path / "tmp"
    tmp.mkdir()
    before_sys = {k: open(f"/proc/sys/net/core/{k}").read() for k in ("rmem_max", "rmem_default", "wmem_max")}
    before_tmp = {n for n in os.listdir("/tmp") if n.startswith("rigsync")}
    env = dict(os.environ, TMPDIR=str(tmp), SUDO_UID="65534", SUDO_GID="65534", SUDO_USER="nobody")
    env.pop(netns.INSIDE_ENV, None)
    t0 = time.strftime("%Y%m%d")
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "sim", "--duration", "3"], capture_output=True,
                       text=True, env=env, timeout=180)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    left = os.listdir(tmp)
    assert len(left) == 1 and left[0].startswith(f"rigsync-sim-nobody-{t0}"), left
    out = tmp / left[0]
    assert f"log: {out}/rig.lcm" in r.stdout
    assert (out / "rig.lcm").stat().st_size > 0
    assert any(n.startswith("camera") for n in os.listdir(out)), "the camera (the namespace part) did not run"
    for root, dirs, files in os.walk(out):
        for n in [root, *(os.path.join(root, f) for f in files)]:
            st = os.lstat(n)
            assert (st.st_uid, st.st_gid) == (65534, 65534), n
    assert os.stat(out).st_mode & 0o777 == 0o755
    assert {k: open(f"/proc/sys/net/core/{k}").read() for k in before_sys} == before_sys
    assert {n for n in os.listdir("/tmp") if n.startswith("rigsync")} <= before_tmp, "something left in /tmp"
