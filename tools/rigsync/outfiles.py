"""Checked inputs and all-or-nothing outputs of the tools: a log that cannot be one is an error naming the file and
the problem; an output is written under a temporary name and renamed into place only when it is complete, so a
failure (a full disk, a read-only folder) leaves no partial file behind and nothing already there is lost."""
from __future__ import annotations

import contextlib
import errno
import os
import shutil
import stat
import tempfile
from typing import IO, Iterator


class InputError(ValueError):
    """A tool's input file that cannot be used; the message names the file and the problem."""


class OutputError(RuntimeError):
    """An output that could not be written; the message names the path and the problem (nothing was left)."""


def check_log(path: str) -> int:
    """The size of the LCM log at path; InputError when it is missing, a directory, unreadable or empty."""
    try:
        st = os.stat(path)
    except OSError as e:
        raise InputError(f"{path}: cannot open the log: {e.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{path}: is a directory, not an LCM log")
    try:
        with open(path, "rb") as f:
            f.read(1)
    except OSError as e:
        raise InputError(f"{path}: cannot read the log: {e.strerror}") from None
    if stat.S_ISREG(st.st_mode) and st.st_size == 0:
        raise InputError(f"{path}: is empty (0 bytes): not an LCM log")
    return st.st_size


def check_events(path: str, report: object) -> None:
    """InputError when a whole pass over the log found no event in it (a LogReport)."""
    if getattr(report, "events", 0) == 0:
        raise InputError(f"{path}: no LCM event in its {getattr(report, 'file_bytes', 0)} bytes: not an LCM log")


def describe(e: OSError, path: str | None = None) -> str:
    """'PATH: what went wrong' for an OSError, with a hint for the failures a user can mend."""
    where = path or e.filename or "?"
    what = e.strerror or str(e)
    if e.errno in (errno.ENOSPC, errno.EDQUOT):
        what += " (the disk is full: free some space or choose another output folder)"
    elif e.errno in (errno.EROFS, errno.EACCES, errno.EPERM):
        what += " (choose an output folder you can write to)"
    elif e.errno == errno.EFBIG:
        what += " (over the file size limit)"
    return f"{where}: {what}"


def _tmp_name(path: str) -> str:
    d, b = os.path.split(os.path.abspath(path))
    return os.path.join(d, f".{b}.tmp-{os.getpid()}")


def check_output_folder(d: str) -> None:
    """OutputError unless a file can be created in the folder d."""
    if not os.path.isdir(d):
        raise OutputError(f"{d}: the output folder does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=".rigsync-probe-", dir=d)
    except OSError as e:
        raise OutputError(describe(e, d)) from None
    os.close(fd)
    os.unlink(probe)


@contextlib.contextmanager
def atomic_file(path: str, mode: str = "w", **kw: object) -> Iterator[IO]:
    """open(path, mode) whose content appears at path only when the block ends without an error (written to a
    hidden temporary name in the same folder, flushed, renamed); on an error the temporary file is removed and
    the error becomes OutputError naming path."""
    tmp = _tmp_name(path)
    try:
        with open(tmp, mode, **kw) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as e:
        _unlink(tmp)
        raise OutputError(describe(e, path)) from None
    except BaseException:
        _unlink(tmp)
        raise


def _unlink(p: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(p)


class StagedOutput:
    """Output entries (files or folders) of one run, built inside a hidden staging folder next to them and moved
    into place together by commit(); abort() (or leaving the `with` block on an error) removes everything staged.

        with StagedOutput(out) as st:
            write_into(st.path("csv"))            # out/.rigsync-stage-PID/csv
            st.commit()                           # out/csv replaced; an older out/csv is removed only then
    """

    def __init__(self, out: str) -> None:
        self.out = out
        try:
            os.makedirs(out, exist_ok=True)
        except OSError as e:
            raise OutputError(describe(e, out)) from None
        check_output_folder(out)
        self.stage = os.path.join(out, f".rigsync-stage-{os.getpid()}")
        shutil.rmtree(self.stage, ignore_errors=True)
        try:
            os.mkdir(self.stage)
        except OSError as e:
            raise OutputError(describe(e, out)) from None
        self.names = []

    def path(self, name: str) -> str:
        """Where to write the entry that commit() moves to out/name."""
        if name not in self.names:
            self.names.append(name)
        return os.path.join(self.stage, name)

    def commit(self) -> None:
        """Moves every staged entry to out/ (renames within one folder: no copy, no partial state is visible)."""
        try:
            old = os.path.join(self.stage, ".old")
            os.mkdir(old)
            for name in self.names:
                src, dst = os.path.join(self.stage, name), os.path.join(self.out, name)
                if not os.path.lexists(src):
                    continue
                if os.path.lexists(dst):
                    os.rename(dst, os.path.join(old, name))
                os.rename(src, dst)
        except OSError as e:
            raise OutputError(describe(e, self.out)) from None
        finally:
            self.abort()

    def abort(self) -> None:
        shutil.rmtree(self.stage, ignore_errors=True)

    def __enter__(self) -> StagedOutput:
        return self

    def __exit__(self, *exc: object) -> None:
        self.abort()
