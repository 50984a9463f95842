"""rigsync tools; also the home of the LCM types that lcm-gen builds (rigsync.imu_t, ...)."""
import glob as _glob
import importlib as _importlib
import os as _os

_here = _os.path.dirname(_os.path.abspath(__file__))
_repo = _os.path.dirname(_os.path.dirname(_here))


def _types_dirs():
    env = _os.environ.get("RIGSYNC_TYPES_DIR")
    if env:
        yield env
    yield _os.path.join(_here, "_lcmtypes_gen")
    yield _os.path.join(_repo, "build", "lcmtypes", "python", "rigsync")
    yield "/usr/local/share/rigsync/python/rigsync"
    yield "/usr/share/rigsync/python/rigsync"


TYPES_DIR = None
for _d in _types_dirs():
    if _os.path.isfile(_os.path.join(_d, "header_t.py")):
        TYPES_DIR = _d
        break

LCM_TYPE_NAMES = []
if TYPES_DIR is not None:
    # lcm-gen's modules refer to each other as rigsync.<type>, so they live in this package's path
    __path__.append(TYPES_DIR)
    for _f in sorted(_glob.glob(_os.path.join(TYPES_DIR, "*_t.py"))):
        _name = _os.path.basename(_f)[:-3]
        globals()[_name] = getattr(_importlib.import_module("rigsync." + _name), _name)
        LCM_TYPE_NAMES.append(_name)


def require_types() -> None:
    """Raise a clear error when the generated LCM types are missing."""
    if TYPES_DIR is None:
        raise RuntimeError("rigsync LCM types not found: run `make` (they are generated into build/lcmtypes)")
