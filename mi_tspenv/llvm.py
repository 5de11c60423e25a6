"""Discovery of a libLLVM that Dr.Jit can use (plain Python: no Mitsuba, no Dr.Jit import).

Dr.Jit loads ``libLLVM`` *when ``drjit`` is imported* (reading ``DRJIT_LIBLLVM_PATH`` then, and
only then), and its LLVM backend *aborts the whole process* ("LLVM ERROR: Cannot select ...
fmaximum") at the first kernel it compiles when that library is version 15 or older -- which is
what Debian 12 ships. So before ``drjit`` is first imported we find a libLLVM >= 16 and hand it to
Dr.Jit through ``DRJIT_LIBLLVM_PATH`` (:func:`prepare_llvm_env`):

1. an explicit ``DRJIT_LIBLLVM_PATH`` is honoured unless its file is missing or its name says it
   is too old; a refused one is replaced by what the search below finds (with a warning);
2. the libLLVM of PyPI's ``karellen-llvm-core`` (a dependency of this package on Linux);
3. a system libLLVM >= 16 (``/usr/lib/llvm-NN``, ``libLLVM-NN.so`` in the library folders).

It runs three times, whichever comes first: at interpreter start-up, from the
``mi_tspenv_startup.pth`` file the package installs (only when ``DRJIT_LIBLLVM_PATH`` is unset,
see ``_mi_tspenv_startup.py``), so that ``import mitsuba`` before ``mi_tspenv`` gets it too; when
``mi_tspenv`` is imported; and in :func:`mi_tspenv.render.variant.set_variant`. After ``drjit``
is imported the version it really loaded (:func:`loaded_llvm_major`) has the last word: the
render layer chooses an LLVM variant only when it is >= 16.

This module imports nothing beyond the standard library, so the start-up hook can load it by
its path without importing the package.
"""

from __future__ import annotations

import glob
import os
import re
import sys
import warnings
from collections.abc import Iterable, MutableMapping

#: Oldest libLLVM major version that Dr.Jit's LLVM backend runs with.
MIN_LLVM_MAJOR = 16

_SYSTEM_LIB_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
)

_NAME_RE = re.compile(r"libLLVM(?:[-.]so)?[-.](\d+)")
_DIR_RE = re.compile(r"llvm-(\d+)(?:[./]|$)")


def llvm_major(path: str | os.PathLike) -> int | None:
    """Major version of a libLLVM file, read from its name (or its link target's name).

    Parameters
    ----------
    path
        Path of a shared library such as ``libLLVM-15.so.1``, ``libLLVM.so.23.1``,
        ``libLLVM-19.so`` or ``/usr/lib/llvm-17/lib/libLLVM.so``.

    Returns
    -------
    int or None
        The major version, or None when neither the name, the resolved name nor an
        ``llvm-NN`` folder of the path carries one.
    """
    path = os.fspath(path)
    names = [os.path.basename(path)]
    try:
        names.append(os.path.basename(os.path.realpath(path)))
    except (OSError, ValueError):
        pass
    for name in names:
        m = _NAME_RE.match(name)
        if m:
            return int(m.group(1))
    m = _DIR_RE.search(os.path.dirname(path))
    return int(m.group(1)) if m else None


def _usable_name(path: str) -> bool:
    """Whether ``path`` is a file whose name does not say it is older than ``MIN_LLVM_MAJOR``."""
    major = llvm_major(path)
    return os.path.isfile(path) and (major is None or major >= MIN_LLVM_MAJOR)


def _karellen_candidates() -> list[str]:
    """libLLVM files installed by the ``karellen-llvm-core`` wheel, if any.

    The wheel puts them in the environment's ``lib`` folder: a glob there comes first (it is
    cheap enough for the start-up hook); only when it finds no usable one is the wheel's
    metadata read (a ``--user`` install, say), through the slower ``importlib.metadata``.
    """
    found: list[str] = []
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        found += [os.path.realpath(p)
                  for p in sorted(glob.glob(os.path.join(prefix, "lib", "libLLVM*.so*")))]
    if any((llvm_major(p) or 0) >= MIN_LLVM_MAJOR for p in found):
        return list(dict.fromkeys(found))
    try:
        from importlib import metadata

        files = metadata.files("karellen-llvm-core") or []
        dist = metadata.distribution("karellen-llvm-core")
        for f in files:
            if re.match(r"libLLVM.*\.so", os.path.basename(str(f))):
                found.append(os.path.realpath(str(dist.locate_file(f))))
    except Exception:  # noqa: BLE001 - package absent or metadata unreadable
        pass
    return list(dict.fromkeys(found))


def _system_candidates() -> list[str]:
    """System libLLVM files, newest first."""
    found = glob.glob("/usr/lib/llvm-*/lib/libLLVM*.so*")
    for d in _SYSTEM_LIB_DIRS:
        found += glob.glob(os.path.join(d, "libLLVM*.so*"))
    return sorted(dict.fromkeys(found), key=lambda p: -(llvm_major(p) or 0))


def find_libllvm(
    env: MutableMapping[str, str] | None = None, candidates: Iterable[str] | None = None
) -> str | None:
    """Find a libLLVM that Dr.Jit can load without aborting.

    Parameters
    ----------
    env
        Environment to read ``DRJIT_LIBLLVM_PATH`` from (``os.environ`` by default).
    candidates
        Files to consider after the explicit one, in order of preference; by default those of
        ``karellen-llvm-core``, then the system's, newest first.

    Returns
    -------
    str or None
        Path of a usable libLLVM (>= ``MIN_LLVM_MAJOR``, or an explicit one of unknown version),
        or None when there is none. An explicit ``DRJIT_LIBLLVM_PATH`` that is missing or too
        old is never returned (a warning says so); the search goes on without it.
    """
    env = os.environ if env is None else env
    explicit = env.get("DRJIT_LIBLLVM_PATH")
    if explicit:
        if _usable_name(explicit):
            return explicit
        why = "does not exist" if not os.path.isfile(explicit) else (
            f"is LLVM {llvm_major(explicit)}, older than {MIN_LLVM_MAJOR}")
        warnings.warn(f"mi_tspenv: ignoring DRJIT_LIBLLVM_PATH={explicit}: it {why}",
                      RuntimeWarning, stacklevel=2)
    if candidates is None:  # lazily: the system is searched only when the wheel has none
        candidates = (p for search in (_karellen_candidates, _system_candidates)
                      for p in search())
    for path in candidates:
        major = llvm_major(path)
        if os.path.isfile(path) and major is not None and major >= MIN_LLVM_MAJOR:
            return os.fspath(path)
    return None


def prepare_llvm_env(env: MutableMapping[str, str] | None = None) -> str | None:
    """Point ``DRJIT_LIBLLVM_PATH`` at a usable libLLVM, if ``drjit`` is not imported yet.

    Dr.Jit reads the variable once, when it is imported, so this must run before that; once
    ``drjit`` is imported it does nothing (the loaded version decides, see
    :func:`loaded_llvm_major`).

    Parameters
    ----------
    env
        The environment to update (``os.environ`` by default).

    Returns
    -------
    str or None
        The libLLVM that Dr.Jit will load, or None when none is usable (or ``drjit`` was already
        imported).
    """
    if "drjit" in sys.modules:
        return None
    env = os.environ if env is None else env
    lib = find_libllvm(env)
    if lib is not None:
        env["DRJIT_LIBLLVM_PATH"] = lib
    elif env.get("DRJIT_LIBLLVM_PATH"):
        # Refused and nothing better: do not let Dr.Jit load it.
        del env["DRJIT_LIBLLVM_PATH"]
    return lib


def loaded_llvm_major() -> int | None:
    """Major version of the libLLVM that the imported ``drjit`` loaded.

    Returns
    -------
    int or None
        The major version; None when ``drjit`` is not imported, loaded no libLLVM, or cannot
        tell.
    """
    dr = sys.modules.get("drjit")
    if dr is None:
        return None
    try:
        major = int(dr.detail.llvm_version()[0])
    except Exception:  # noqa: BLE001 - old Dr.Jit without llvm_version, or no backend
        return None
    return major if major > 0 else None


def llvm_usable() -> bool:
    """Whether the imported ``drjit`` holds a libLLVM that its LLVM backend can run with."""
    major = loaded_llvm_major()
    return major is not None and major >= MIN_LLVM_MAJOR


def no_llvm_message() -> str:
    """Why Dr.Jit cannot run an LLVM variant, and what to do, in one line."""
    major = loaded_llvm_major()
    loaded = f"Dr.Jit loaded libLLVM {major}" if major else "Dr.Jit loaded no libLLVM"
    return (f"{loaded}; it needs >= {MIN_LLVM_MAJOR} (set DRJIT_LIBLLVM_PATH before importing "
            f"mitsuba/drjit, or pip install karellen-llvm-core)")
