"""The message types: every .lcm file is generated for Python and Java, and lcm-spy's type scan finds them all."""
import glob
import os
import shutil
import subprocess

import pytest

import rigsync
from rigsync import paths

LCM_FILES = sorted(os.path.basename(f)[:-4] for f in glob.glob(os.path.join(paths.REPO, "lcmtypes", "*.lcm")))
REQUIRED = ["header_t", "imu_t", "ins_t", "image_t", "pps_t", "trigger_t", "tag_detections_t", "camera_fix_t",
            "pose_t", "innovation_t", "health_t", "truth_t"]


def test_every_required_type_is_defined_one_file_each():
    for t in REQUIRED:
        assert t in LCM_FILES, f"lcmtypes/{t}.lcm missing"
    for t in LCM_FILES:
        text = open(os.path.join(paths.REPO, "lcmtypes", t + ".lcm")).read()
        assert f"struct {t}" in text and text.count("struct ") == 1, f"{t}.lcm must hold exactly struct {t}"


def test_every_field_has_a_comment():
    for t in LCM_FILES:
        for n, line in enumerate(open(os.path.join(paths.REPO, "lcmtypes", t + ".lcm")), 1):
            s = line.strip()
            if s.endswith(";") and not s.startswith(("package", "//")):
                assert "//" in s, f"lcmtypes/{t}.lcm:{n}: field without a units/frame comment: {s}"


def test_header_and_imu_contract_fields():
    h = rigsync.header_t()
    for f in ("t_ns", "t_host_ns", "t_dev", "seq", "sync"):
        assert f in h.__slots__
    m = rigsync.imu_t()
    for f in ("header", "gyro_rad_s", "accel_m_s2", "dtheta_rad", "dvel_m_s", "temperature_c", "counter",
              "startup_flags", "operation_flags", "bit_flags"):
        assert f in m.__slots__
    m.gyro_rad_s = [0.1, 0.2, 0.3]
    m.header.t_ns = 1234567890123456789
    back = rigsync.imu_t.decode(m.encode())
    assert list(back.gyro_rad_s) == [0.1, 0.2, 0.3] and back.header.t_ns == 1234567890123456789


def test_python_types_cover_every_lcm_file():
    assert sorted(set(rigsync.LCM_TYPE_NAMES)) == LCM_FILES


@pytest.mark.skipif(shutil.which("javac") is None, reason="no javac on this machine")
def test_lcm_spy_type_database_finds_every_rigsync_type(tmp_path):
    jar = paths.types_jar()
    assert os.path.exists(jar), "build/share/java/rigsync_lcmtypes.jar not built"
    cp = paths.lcm_jar()
    subprocess.run(["javac", "-nowarn", "-cp", cp, "-d", str(tmp_path),
                    os.path.join(paths.REPO, "tests", "java", "TypeScan.java")], check=True)
    r = subprocess.run(["java", "-cp", os.pathsep.join([cp, jar, str(tmp_path)]), "TypeScan", *LCM_FILES],
                       capture_output=True, text=True, timeout=120)
    print(r.stdout)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.count(" found") == len(LCM_FILES)
