"""Files that are never half-written: write to a temporary file beside the target, then rename.

A reader (or a resumed run) sees either the old file or the complete new one, never a part.
The temporary file is flushed to disk (``fsync``) before the rename and the folder after it, so
a power loss too leaves the old file or the new one.

A temporary file is named ``.<name>.<host>-<pid>.<random><suffix>`` after its writer, so that a
process killed in the middle of a write (``SIGKILL``, a lost machine) leaves litter that a later
run can tell from a write still in flight: :func:`stale_temps` finds it.
"""

from __future__ import annotations

import json
import os
import platform
import re
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def atomic_path(path: str | os.PathLike, suffix: str = ".tmp") -> Iterator[str]:
    """A temporary file name to write ``path`` through; renamed onto ``path`` on success.

    Parameters
    ----------
    path
        The final file; its folder is created when missing.
    suffix
        Suffix of the temporary name (writers that pick a format by suffix need the real one).

    Yields
    ------
    str
        The temporary file's path. On an exception it is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{writer_tag()}.",
                               suffix=suffix)
    os.close(fd)
    try:
        yield tmp
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp's 0600 -> what a plain open() would give
        fd = os.open(tmp, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)


#: Seconds after which another host's temporary file counts as litter (its writer is gone: no
#: atomic write takes that long).
STALE_AFTER_S = 3600.0
#: An :func:`atomic_path` temporary name: target, host, pid, mkstemp's 8 characters, suffix.
TEMP_NAME = re.compile(r"\.(?P<target>.+)\.(?P<host>[A-Za-z0-9]+)-(?P<pid>[0-9]+)"
                       r"\.[a-z0-9_]{8}\.[A-Za-z0-9]+")


def _host() -> str:
    return re.sub(r"[^A-Za-z0-9]", "", platform.node())[:32] or "host"


def writer_tag() -> str:
    """``<host>-<pid>`` of this process, as its temporary file names carry it."""
    return f"{_host()}-{os.getpid()}"


def _running(pid: int) -> bool:
    """Whether process ``pid`` of this host runs (a zombie, killed and not yet reaped, does
    not)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True
    return stat.rpartition(")")[2].split()[:1] != ["Z"]


def stale_temps(folder: str | os.PathLike, target: re.Pattern[str],
                max_age_s: float = STALE_AFTER_S) -> list[Path]:
    """The temporary files :func:`atomic_path` left in ``folder`` whose writer is gone.

    Parameters
    ----------
    folder
        Where to look (not below).
    target
        The final names whose temporary files count (matched whole, e.g. ``frame_\\d+\\.exr``);
        nothing else is ever listed.
    max_age_s
        Age (since the last change) after which a temporary file of another host counts.

    Returns
    -------
    list of Path
        Plain files named as :func:`atomic_path` names them, for a name ``target`` matches,
        written by a process of this host that no longer runs, or by another host and not
        changed for ``max_age_s`` seconds. A write in flight (its process runs, or another
        host's recent file) is never listed.
    """
    out = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return out
    host, now = _host(), time.time()
    for e in entries:
        m = TEMP_NAME.fullmatch(e.name)
        if m is None or not target.fullmatch(m["target"]) or not e.is_file(follow_symlinks=False):
            continue
        if m["host"] == host:
            gone = not _running(int(m["pid"]))
        else:
            try:
                gone = now - e.stat(follow_symlinks=False).st_mtime > max_age_s
            except OSError:
                continue
        if gone:
            out.append(Path(e.path))
    return out


def _fsync_dir(folder: Path) -> None:
    """Flush a folder's entries (the rename) to disk; nothing where folders cannot be opened."""
    try:
        fd = os.open(folder, os.O_RDONLY | getattr(os, "O_DIRECTORY", 0))
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        f.write(data)


def write_json(path: str | os.PathLike, obj) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    text = json.dumps(obj, indent=1, sort_keys=True, default=str) + "\n"
    atomic_write_bytes(path, text.encode())
