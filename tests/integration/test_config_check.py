"""`rigsync config check` on an installed root (make install DESTDIR): a good configuration passes, and each kind of
mistake (a service option from /etc/default/rigsync, a typo in a variable's name, a bad line, the rig file, the
tuning file, the status page's address) fails, naming the file and line, through the services' own parsers."""
import os
import re
import shutil
import subprocess
import sys

import pytest

from rigtest import make_install


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    return make_install(tmp_path_factory.mktemp("cfg") / "root")


@pytest.fixture
def fresh(root, tmp_path):
    """A copy of the installed root's /etc for one test to break (binaries and units shared, read-only)."""
    mine = tmp_path / "root"
    mine.mkdir()
    for d in os.listdir(root):
        if d == "etc":
            shutil.copytree(root / d, mine / d, symlinks=True)
        else:
            os.symlink(root / d, mine / d)
    return mine


def check(root):
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "config", "check", "--root", str(root)],
                       capture_output=True, text=True, timeout=120)
    return r.returncode, r.stdout + r.stderr


def line_of(path, prefix):
    for n, line in enumerate(open(path), 1):
        if line.startswith(prefix):
            return n
    raise AssertionError(f"{prefix} not in {path}")


def edit(path, old, new):
    text = path.read_text()
    assert re.search(old, text, re.M), (old, path)
    path.write_text(re.sub(old, new, text, count=1, flags=re.M))


def test_the_installed_configuration_checks_clean(root):
    rc, out = check(root)
    assert rc == 0, out
    units = sorted(f for f in os.listdir(root / "usr/lib/systemd/system") if f.endswith(".service"))
    for u in units:
        assert re.search(rf"^  ok   {re.escape(u)}", out, re.M), (u, out)
    # the services did the checking: each says so in its own words
    for s in ("camera", "dmu11", "estimator", "pps", "rovins", "tags", "trigger", "web", "lcm-local"):
        assert f"rigsync-{s}: configuration ok" in out, (s, out)
    assert out.rstrip().endswith("configuration ok")


def test_each_bad_setting_is_reported_by_its_service_with_the_file_and_line(fresh):
    """One run, many mistakes: each unit judges its own; the others stay ok."""
    default = fresh / "etc/default/rigsync"
    edit(default, r"^RIGSYNC_PPS_EDGE=.*$", "RIGSYNC_PPS_EDGE=gpiod:gpiochip0:eighteen")
    edit(default, r"^RIGSYNC_SITE_ORIGIN=.*$", "RIGSYNC_SITE_ORIGIN=45.0,5.0")
    edit(default, r"^RIGSYNC_WEB_ADDRESS=.*$", "RIGSYNC_WEB_ADDRESS=the-lan")
    with open(default, "a") as f:
        f.write("RIGSYNC_WEB_PROT=8080\n")
        f.write('RIGSYNC_DMU11_LATENCY="--latency-us fast"\n')
    tuning = fresh / "etc/rigsync/tuning.yaml"
    with open(tuning, "a") as f:  # the example has every key commented out: a section of our own
        f.write("imu:\n  rate_hz: 200.0\n  rate_hz_typo: 3\n")
    rc, out = check(fresh)
    assert rc == 1, out
    n = line_of(default, "RIGSYNC_PPS_EDGE=")
    assert "FAIL rigsync-pps.service" in out and "'eighteen' is not a line offset" in out, out
    assert f"(${{RIGSYNC_PPS_EDGE}} = 'gpiod:gpiochip0:eighteen' from /etc/default/rigsync:{n})" in out, out
    n = line_of(default, "RIGSYNC_SITE_ORIGIN=")
    assert "FAIL rigsync-rovins.service" in out and "'45.0,5.0' is not LAT,LON,ALT" in out, out
    assert f"(${{RIGSYNC_SITE_ORIGIN}} = '45.0,5.0' from /etc/default/rigsync:{n})" in out
    assert "FAIL rigsync-web.service" in out and "--bind 'the-lan': not an IPv4 or IPv6" in out, out
    n = line_of(default, "RIGSYNC_WEB_PROT=")
    assert f"/etc/default/rigsync:{n}: RIGSYNC_WEB_PROT is read by no unit" in out, out
    # a lone $VAR adds its words: split, then judged by the service
    n = line_of(default, "RIGSYNC_DMU11_LATENCY=")
    assert "FAIL rigsync-dmu11.service" in out and "--latency-us: 'fast' is not a number" in out, out
    assert f"(${{RIGSYNC_DMU11_LATENCY}} = '--latency-us fast' from /etc/default/rigsync:{n})" in out, out
    n = line_of(tuning, "  rate_hz_typo:")
    assert "FAIL rigsync-estimator.service" in out and f"tuning.yaml: imu.rate_hz_typo: unknown key (line {n})" in out
    for ok in ("camera", "tags", "trigger", "recorder", "lcm-local"):
        assert f"ok   rigsync-{ok}.service" in out, (ok, out)
    assert "6 problem(s)" in out, out


def test_a_broken_line_of_the_settings_is_an_error_with_its_line(fresh):
    default = fresh / "etc/default/rigsync"
    with open(default, "a") as f:
        f.write("this is not a setting\n")
    n = line_of(default, "this is not")
    rc, out = check(fresh)
    assert rc == 1 and f"/etc/default/rigsync:{n}: not a KEY=VALUE line" in out, out


def test_the_rig_file_is_checked_by_the_estimator_and_tags_parsers(fresh):
    rig = fresh / "etc/rigsync/rig.yaml"
    edit(rig, r"^(  fx:) .*$", r"\1 abc")
    n = line_of(rig, "  fx:")
    rc, out = check(fresh)
    assert rc == 1, out
    for s in ("estimator", "tags"):
        assert f"FAIL rigsync-{s}.service" in out, out
    assert out.count(f"/etc/rigsync/rig.yaml: camera.fx: expected a finite number, got 'abc' (line {n})") == 2, out
