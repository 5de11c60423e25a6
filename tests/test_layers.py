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


# -- the layers of docs/architecture.md: a module imports only from its own layer or below ----

import ast  # noqa: E402
from pathlib import Path  # noqa: E402

PACKAGE = Path(__file__).resolve().parents[1] / "mi_tspenv"

#: Bottom first; a module belongs to the layer of the longest prefix naming it.
LAYERS = (
    ("infra", ("mi_tspenv.fileio", "mi_tspenv.llvm", "mi_tspenv._import_hook",
               "mi_tspenv.resources")),
    ("geometry", ("mi_tspenv.sphere", "mi_tspenv._sphere_kernels", "mi_tspenv.lights",
                  "mi_tspenv._light_kernels", "mi_tspenv.kcenter", "mi_tspenv._kcenter_kernels",
                  "mi_tspenv.metrics")),
    ("frames", ("mi_tspenv.frameio", "mi_tspenv.sequence", "mi_tspenv.generators")),
    ("registry", ("mi_tspenv.methods",)),
    ("samplers", ("mi_tspenv.tsp", "mi_tspenv.baselines", "mi_tspenv.params")),
    ("store", ("mi_tspenv.state", "mi_tspenv.store", "mi_tspenv.lightstore",
               "mi_tspenv.sample_pass", "mi_tspenv.runfolder")),
    ("render", ("mi_tspenv.render",)),
    ("report", ("mi_tspenv.report",)),
    ("studies", ("mi_tspenv.studies",)),
    ("cli", ("mi_tspenv.cli", "mi_tspenv.__main__")),
)
#: Importing the package itself gives its public API, which needs the registry layer and below.
ROOT_LAYER = "registry"
#: Imports against the order, each inside the function that needs it, with the reason.
EXCEPTIONS = {
    ("mi_tspenv.generators.sunsky", "mi_tspenv.render.variant"):
        "the sunsky sequence bakes Mitsuba's own sunsky emitter, in an RGB variant",
}
#: Modules below the render layer that may import Mitsuba inside a function (never at the top).
MITSUBA_INSIDE_FUNCTIONS = {"mi_tspenv.generators.sunsky"}
_RANK = {name: i for i, (name, _) in enumerate(LAYERS)}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _layer(module: str) -> str | None:
    if module == "mi_tspenv":
        return ROOT_LAYER
    best = None
    for layer, prefixes in LAYERS:
        for p in prefixes:
            if (module == p or module.startswith(p + ".")) and (best is None
                                                                 or len(p) > len(best[1])):
                best = (layer, p)
    return best[0] if best else None


def _imports(path: Path) -> list[tuple[str, bool]]:
    """``(imported module, at module level)`` of every import in ``path``."""
    module = _module_name(path)
    package = module.split(".") if path.name == "__init__.py" else module.split(".")[:-1]
    tree = ast.parse(path.read_text())
    top = {id(n) for n in tree.body} | {id(c) for n in tree.body if isinstance(n, ast.If)
                                       for c in n.body + n.orelse}
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, id(node) in top) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = ".".join(package[: len(package) - node.level + 1])
                name = f"{base}.{node.module}" if node.module else base
            else:
                name = node.module or ""
            if node.module is None:  # from . import x: x may be a module
                out += [(f"{name}.{a.name}", id(node) in top) for a in node.names]
            else:
                out.append((name, id(node) in top))
    return out


def _modules() -> list[Path]:
    return sorted(p for p in PACKAGE.rglob("*.py") if "__pycache__" not in p.parts)


def test_every_module_has_a_layer():
    missing = [_module_name(p) for p in _modules()
               if _module_name(p) != "mi_tspenv" and _layer(_module_name(p)) is None]
    assert missing == [], ("add these modules to a layer of docs/architecture.md and of "
                           f"LAYERS in tests/test_layers.py: {missing}")


def _upward_imports() -> list[str]:
    bad = []
    for path in _modules():
        source = _module_name(path)
        if source == "mi_tspenv":
            continue  # the package's API glue (it sets Mitsuba up lazily)
        for target, _ in _imports(path):
            if not target.startswith("mi_tspenv"):
                continue
            while _layer(target) is None and "." in target:  # from .x import name
                target = target.rsplit(".", 1)[0]
            if target == "mi_tspenv.__version__":
                continue
            src, dst = _layer(source), _layer(target)
            if _RANK[dst] > _RANK[src] and (source, target) not in EXCEPTIONS:
                bad.append(f"{source} ({src}) imports {target} ({dst})")
    return bad


def test_no_layer_imports_an_upper_one():
    assert _upward_imports() == []


def _low_mitsuba_imports() -> list[str]:
    bad = []
    for path in _modules():
        source = _module_name(path)
        layer = _layer(source) if source != "mi_tspenv" else "infra"
        if _RANK[layer] >= _RANK["render"]:
            continue
        for target, at_top in _imports(path):
            if target.split(".")[0] in ("mitsuba", "drjit") and (
                    at_top or source not in MITSUBA_INSIDE_FUNCTIONS):
                bad.append(f"{source} imports {target}" + (" at module level" if at_top else ""))
    return bad


def test_mitsuba_only_in_the_render_layer_and_above():
    assert _low_mitsuba_imports() == []


def test_the_layer_scan_sees_upward_imports(tmp_path, monkeypatch):
    """The scan itself: a planted upward import (at module level and in a function) and a
    planted module-level Mitsuba import are found."""
    fake = tmp_path / "mi_tspenv"
    (fake / "tsp").mkdir(parents=True)
    (fake / "__init__.py").write_text("")
    (fake / "tsp" / "__init__.py").write_text("")
    (fake / "tsp" / "x.py").write_text("from ..render import loop\nimport mitsuba\n"
                                       "def f():\n    from ..report import charts\n")
    monkeypatch.setattr(sys.modules[__name__], "PACKAGE", fake)
    assert sorted(_imports(fake / "tsp" / "x.py")) == [
        ("mi_tspenv.render", True), ("mi_tspenv.report", False), ("mitsuba", True)]
    assert _upward_imports() == [
        "mi_tspenv.tsp.x (samplers) imports mi_tspenv.render (render)",
        "mi_tspenv.tsp.x (samplers) imports mi_tspenv.report (report)"]
    assert _low_mitsuba_imports() == ["mi_tspenv.tsp.x imports mitsuba at module level"]
