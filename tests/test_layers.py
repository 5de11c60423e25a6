"""What importing a part of the package loads (checked in a fresh interpreter each)."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest


def _loaded_after(statement: str, watched: tuple[str, ...]) -> list[str]:
    """The modules of ``watched`` in ``sys.modules`` after ``statement``, in a fresh process."""
    code = (f"import sys, json\n{statement}\n"
            f"print(json.dumps([m for m in {list(watched)!r} if m in sys.modules]))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("module", ["mi_tspenv", "mi_tspenv.sphere", "mi_tspenv.lights",
                                    "mi_tspenv.tsp", "mi_tspenv.tsp.superpixels",
                                    "mi_tspenv.tsp.strata"])
def test_numba_loads_lazily(module):
    """The compiled kernels are imported by the functions that use them, not with the modules."""
    assert _loaded_after(f"import {module}", ("numba",)) == []


@pytest.mark.parametrize("module", ["mi_tspenv", "mi_tspenv.tsp", "mi_tspenv.metrics",
                                    "mi_tspenv.baselines", "mi_tspenv.sphere",
                                    "mi_tspenv.methods", "mi_tspenv.sequence",
                                    "mi_tspenv.generators"])
def test_core_imports_without_mitsuba(module):
    """The core is plain numpy: importing it loads neither Mitsuba nor Dr.Jit."""
    assert _loaded_after(f"import {module}", ("mitsuba", "drjit")) == []
