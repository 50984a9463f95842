"""tools/pyproject.toml builds a non-editable wheel holding every subpackage, with its dependencies declared."""
import os
import shutil
import subprocess
import sys
import zipfile

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
TOOLS = os.path.join(REPO, "tools")


def _packages():
    out = []
    for root, dirs, files in os.walk(os.path.join(TOOLS, "rigsync")):
        dirs[:] = [d for d in dirs if not d.startswith(("_", "."))]
        if "__init__.py" in files:
            out.append(os.path.relpath(root, TOOLS).replace(os.sep, "/"))
    return sorted(out)


def test_wheel_holds_every_subpackage_and_declares_its_dependencies(tmp_path):
    # built from a clean copy: setuptools' in-tree build/ would keep files a checkout no longer has
    src = tmp_path / "tools"
    shutil.copytree(TOOLS, src, ignore=shutil.ignore_patterns("build", "dist", "*.egg-info", "__pycache__",
                                                               "_lcmtypes_gen"))
    r = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
                        "-w", str(tmp_path / "dist"), str(src)], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    wheels = os.listdir(tmp_path / "dist")
    assert len(wheels) == 1 and wheels[0].startswith("rigsync-") and wheels[0].endswith(".whl"), wheels
    whl = tmp_path / "dist" / wheels[0]
    with zipfile.ZipFile(whl) as z:
        names = z.namelist()
        meta = z.read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
        entry = z.read(next(n for n in names if n.endswith(".dist-info/entry_points.txt"))).decode()
    for pkg in _packages():
        assert f"{pkg}/__init__.py" in names, pkg
    assert not any("_lcmtypes_gen" in n or "__pycache__" in n for n in names)     # generated code stays out
    requires = {line.split(":", 1)[1].strip().split(">")[0].split("=")[0].split(";")[0].strip().lower()
                for line in meta.splitlines() if line.startswith("Requires-Dist:") and "extra ==" not in line}
    for dep in ("lcm", "numpy", "pyarrow", "matplotlib", "pyyaml", "tqdm", "opencv-python-headless", "mcap",
                "rosbags", "pillow"):
        assert dep in requires, (dep, requires)
    assert "rigsync = rigsync.cli:main" in entry
    # installed from the wheel alone (no source tree on the path), the CLI answers --help
    target = tmp_path / "site"
    r = subprocess.run([sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target), str(whl)],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    env = dict(os.environ, PYTHONPATH=str(target))
    r = subprocess.run([sys.executable, "-c", "import rigsync.cli, sys; print(rigsync.__file__); "
                        "sys.argv = ['rigsync', '--help']; rigsync.cli.main()"],
                       capture_output=True, text=True, timeout=120, env=env, cwd=str(tmp_path))
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines()[0].startswith(str(target)), r.stdout
    for cmd in ("export", "inspect", "plot", "calibrate", "sim", "allan"):
        assert cmd in r.stdout
