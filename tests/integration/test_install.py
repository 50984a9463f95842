"""make install DESTDIR=... PREFIX=/usr: units systemd-analyze verify accepts; users, folders, groups, devices agree."""
import os
import re
import shutil
import subprocess

import pytest

from rigtest import make_install

HOST_UNITS = "/usr/lib/systemd/system"
# groups Debian 12's base-passwd has; every other group a unit or rule names must come from our sysusers.d file
DEBIAN_GROUPS = {"root", "dialout", "systemd-journal", "video", "plugdev", "tty"}


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("systemd-analyze missing (package systemd)")
    dest = tmp_path_factory.mktemp("install") / "root"
    make_install(dest)
    return dest


def units(dest):
    d = dest / "usr" / "lib" / "systemd" / "system"
    return sorted(str(d / f) for f in os.listdir(d) if f.startswith("rigsync"))


def read_unit(path):
    """The unit's [Service] settings: name -> list of values (systemd keys may repeat)."""
    out = {}
    section = None
    for line in open(path):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        if line.startswith("["):
            section = line.strip("[]")
            continue
        k, _, v = line.partition("=")
        out.setdefault((section, k), []).append(v)
    return out


def test_installed_units_verify_with_zero_problems(installed, tmp_path):
    # a root made of the install plus the host's own units (sysinit.target, ...): systemd-analyze then checks
    # every ExecStart= inside that root, so a path that the install does not provide is an error
    root = tmp_path / "root"
    shutil.copytree(installed, root, symlinks=True)
    unitdir = root / "usr" / "lib" / "systemd" / "system"
    for f in os.listdir(HOST_UNITS):
        if not (unitdir / f).exists() and not os.path.islink(unitdir / f):
            src = os.path.join(HOST_UNITS, f)
            if os.path.isdir(src) and not os.path.islink(src):
                shutil.copytree(src, unitdir / f, symlinks=True)
            else:
                shutil.copy2(src, unitdir / f, follow_symlinks=False)
    ours = [str(unitdir / os.path.basename(u)) for u in units(installed)]
    assert len(ours) >= 10, ours
    r = subprocess.run(["systemd-analyze", "verify", "--man=no", f"--root={root}", *ours],
                       capture_output=True, text=True)
    out = (r.stdout + r.stderr).strip()
    assert r.returncode == 0 and out == "", out
    # every ExecStart names an absolute, executable file of the install (no /usr/local left over)
    for u in ours:
        for cmd in read_unit(u).get(("Service", "ExecStart"), []) + read_unit(u).get(("Service", "ExecStop"), []):
            exe = cmd.split()[0].lstrip("-@+!")
            assert exe.startswith("/usr/") and "/usr/local" not in exe, (u, exe)
            assert os.access(str(root) + exe, os.X_OK), (u, exe)
        assert not re.search(r"@[A-Z]+@", open(u).read()), f"{u}: a template placeholder was left"


def test_sysusers_and_tmpfiles_create_the_user_groups_and_data_folder(installed, tmp_path):
    for tool in ("systemd-sysusers", "systemd-tmpfiles"):
        if shutil.which(tool) is None:
            pytest.skip(f"{tool} missing (package systemd)")
    root = tmp_path / "root"
    shutil.copytree(installed, root, symlinks=True)
    # a Debian 12 root without a gpio group: the sysusers file must create it
    (root / "etc" / "group").write_text("root:x:0:\ndialout:x:20:\n")
    (root / "etc" / "passwd").write_text("root:x:0:0:root:/root:/bin/bash\n")
    r = subprocess.run(["systemd-sysusers", f"--root={root}"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    passwd = {ln.split(":")[0]: ln.split(":") for ln in (root / "etc" / "passwd").read_text().splitlines()}
    groups = {ln.split(":")[0]: ln.split(":") for ln in (root / "etc" / "group").read_text().splitlines()}
    assert "rigsync" in passwd and passwd["rigsync"][6] == "/usr/sbin/nologin"
    assert groups["rigsync"][2] == passwd["rigsync"][3], "rigsync's primary group is rigsync"
    assert "rigsync" in groups["dialout"][3].split(",") and groups["dialout"][2] == "20"
    assert "gpio" in groups and "rigsync" in groups["gpio"][3].split(",")
    r = subprocess.run(["systemd-tmpfiles", f"--root={root}", "--create"], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    st = os.stat(root / "var" / "lib" / "rigsync" / "logs")
    assert st.st_uid == int(passwd["rigsync"][2]) and oct(st.st_mode & 0o777) == "0o750"


def test_units_and_udev_rule_agree_on_groups_and_devices(installed):
    sysusers = (installed / "usr" / "lib" / "sysusers.d" / "rigsync.conf").read_text()
    ours = {ln.split()[1] for ln in sysusers.splitlines() if ln.startswith("g ")}
    known = ours | DEBIAN_GROUPS
    rules = (installed / "etc" / "udev" / "rules.d" / "99-rigsync.rules").read_text()
    rule_groups = dict(re.findall(r'KERNEL=="([^"]+)".*GROUP="([^"]+)"', rules))
    assert set(re.findall(r'GROUP="([^"]+)"', rules)) <= known
    assert rule_groups.get("cpu_dma_latency") == "rigsync"
    assert rule_groups.get("gpiochip*") == "gpio"
    for u in units(installed):
        if not u.endswith(".service") or u.endswith("rigsync-lcm-local.service"):
            continue
        s = read_unit(u)
        name = os.path.basename(u)
        assert s.get(("Service", "User")) == ["rigsync"], name
        # Group= would replace the primary group rigsync, which the udev rule grants /dev/cpu_dma_latency
        assert s.get(("Service", "Group"), ["rigsync"]) == ["rigsync"], f"{name}: Group= replaces rigsync"
        supp = {g for v in s.get(("Service", "SupplementaryGroups"), []) for g in v.split()}
        assert supp <= known, f"{name}: unknown groups {supp - known}"
        cmd = " ".join(s[("Service", "ExecStart")])
        allowed = " ".join(s.get(("Service", "DeviceAllow"), []))
        if "--cpu-latency-us" in cmd:
            assert "/dev/cpu_dma_latency" in allowed, f"{name}: --cpu-latency-us without its device"
        for dev in re.findall(r"(/dev/[\w-]+)", cmd):
            assert dev in allowed, f"{name}: {dev} not in DeviceAllow"
            assert "dialout" in supp, f"{name}: serial device {dev} without the dialout group"
        if "--edge" in cmd:
            assert "gpio" in supp and "char-gpiochip" in allowed, name


def test_config_cli_and_recorder_paths_are_installed(installed):
    etc = installed / "etc"
    default = (etc / "default" / "rigsync").read_text()
    assert re.search(r"^RIGSYNC_PPS_EDGE=\S+", default, re.M)
    assert re.search(r"^RIGSYNC_SITE_ORIGIN=\S+", default, re.M)
    assert "RIGSYNC_LCM_LAN" in default
    assert (etc / "rigsync" / "rig.yaml").read_text().strip()
    assert (etc / "rigsync" / "tuning.yaml").read_text().strip()
    rec = read_unit(installed / "usr" / "lib" / "systemd" / "system" / "rigsync-recorder.service")
    assert rec[("Service", "ExecStart")][0].startswith("/usr/bin/rigsync record ")
    assert "--lcm-logger /usr/lib/rigsync/lcm-logger " in rec[("Service", "ExecStart")][0]
    h = subprocess.run([str(installed / "usr" / "lib" / "rigsync" / "lcm-logger"), "--help"], capture_output=True,
                       text=True)
    assert "lcm-logger" in (h.stdout + h.stderr)
    # the CLI runs from the install (its package and the LCM types), not from the source tree
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "RIGSYNC_TYPES_DIR")}
    env["PATH"] = os.path.dirname(shutil.which("python3", path=env["PATH"])) + ":/usr/bin:/bin"
    cli = installed / "usr" / "bin" / "rigsync"
    text = cli.read_text().replace("/usr/lib/rigsync", str(installed / "usr/lib/rigsync")).replace(
        "/usr/share", str(installed / "usr/share"))
    probe = installed / "rigsync-probe"
    probe.write_text(text.replace('exec python3 -m rigsync.cli "$@"',
                                  'exec python3 -c "import rigsync, rigsync.cli; print(rigsync.__file__, '
                                  'rigsync.imu_t.__name__)"'))
    probe.chmod(0o755)
    r = subprocess.run([str(probe)], capture_output=True, text=True, env=env)
    assert r.returncode == 0, r.stderr
    assert str(installed / "usr/lib/rigsync/python/rigsync/__init__.py") in r.stdout and "imu_t" in r.stdout


@pytest.mark.skipif(shutil.which("javac") is None, reason="no javac on this machine")
def test_the_installed_lcm_spy_finds_every_rigsync_type(installed, tmp_path):
    """rigsync-lcm-spy's class path, as the installed wrapper builds it from the installed jars only: lcm-spy's
    own type scan (lcm.spy.LCMTypeDatabase) finds every rigsync type."""
    import glob
    share = installed / "usr" / "share"
    wrapper = (installed / "usr" / "bin" / "rigsync-lcm-spy").read_text()
    assert "lcm.spy.Spy" in wrapper and "/usr/share/java/rigsync_lcmtypes.jar" in wrapper
    jars = [str(share / "java" / "rigsync_lcmtypes.jar")] + sorted(glob.glob(str(share / "rigsync" / "java" / "*.jar")))
    assert any(j.endswith("/lcm.jar") for j in jars), jars
    from rigsync import paths
    subprocess.run(["javac", "-nowarn", "-cp", os.pathsep.join(jars), "-d", str(tmp_path),
                    os.path.join(paths.REPO, "tests", "java", "TypeScan.java")], check=True)
    names = sorted(f[:-4] for f in os.listdir(os.path.join(paths.REPO, "lcmtypes")) if f.endswith(".lcm"))
    r = subprocess.run(["java", "-cp", os.pathsep.join(jars + [str(tmp_path)]), "TypeScan", *names],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0 and r.stdout.count(" found") == len(names), r.stdout + r.stderr
    # and the lcm Python module travels with the CLI (Debian has no python3-lcm)
    assert (installed / "usr/lib/rigsync/python/lcm/__init__.py").exists()
    assert glob.glob(str(installed / "usr/lib/rigsync/python/lcm/_lcm*.so"))
