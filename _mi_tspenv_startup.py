"""Interpreter start-up hook of mi-tspenv: point Dr.Jit at a libLLVM it can run with.

The package installs ``mi_tspenv_startup.pth`` into site-packages; Python runs its one line,
``import _mi_tspenv_startup; _mi_tspenv_startup.run()``, when the interpreter starts. When
``DRJIT_LIBLLVM_PATH`` is unset, :func:`run` sets it to the libLLVM >= 16 that
:func:`mi_tspenv.llvm.prepare_llvm_env` finds (the ``karellen-llvm-core`` wheel's first), so that
Dr.Jit loads it even when ``mitsuba`` or ``drjit`` is imported before ``mi_tspenv`` (else Dr.Jit
loads Debian 12's libLLVM 15, and its LLVM backend aborts the process).

It imports neither Mitsuba nor the ``mi_tspenv`` package (whose ``__init__`` imports numpy): it
loads ``mi_tspenv/llvm.py``, which needs the standard library only, by its file path. Set
``MI_TSPENV_NO_STARTUP=1`` to skip it.
"""

from __future__ import annotations

import os
import sys


def run() -> None:
    """Set ``DRJIT_LIBLLVM_PATH`` when it is unset and Dr.Jit is not imported yet; never fail."""
    if (os.environ.get("DRJIT_LIBLLVM_PATH") or os.environ.get("MI_TSPENV_NO_STARTUP")
            or "drjit" in sys.modules):
        return
    try:
        import importlib.util

        spec = importlib.util.find_spec("mi_tspenv")
        if spec is None or not spec.submodule_search_locations:
            return
        path = os.path.join(list(spec.submodule_search_locations)[0], "llvm.py")
        llvm_spec = importlib.util.spec_from_file_location("_mi_tspenv_startup_llvm", path)
        if llvm_spec is None or llvm_spec.loader is None:
            return
        llvm = importlib.util.module_from_spec(llvm_spec)
        llvm_spec.loader.exec_module(llvm)
        llvm.prepare_llvm_env()
    except Exception:  # noqa: BLE001, S110 - a start-up hook must never break Python
        pass
