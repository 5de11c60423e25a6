"""The method registry (mi_tspenv.methods.METHODS) is the one list of methods."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from mi_tspenv import methods
from mi_tspenv.lights import FrameLights, LightSet

PACKAGE = Path(methods.__file__).resolve().parent


def test_implementations_match_the_declared_kinds():
    methods._load_methods()
    assert set(methods.ONLINE) == set(methods.names(methods.ONLINE_KIND))
    assert set(methods.OFFLINE) == set(methods.names(methods.OFFLINE_KIND))
    assert methods.RENDER_ONLY == methods.names(methods.RENDER_KIND) == ("envmap",)
    assert sorted(methods.method_names()) == sorted(methods.METHODS)
    assert methods.SELF_SIZED == ("tsp",)


def test_an_undeclared_or_misdeclared_method_cannot_register():
    with pytest.raises(ValueError, match="declare it"):
        methods.register_online("nosuch")
    with pytest.raises(ValueError, match="declare it"):
        methods.register_offline("tsp")  # declared online
    with pytest.raises(ValueError, match="choose from tsp, mediancut"):
        methods.info("nosuch")


def test_budget_from_tsp():
    empty = FrameLights(LightSet.empty())
    assert methods.budget_from_tsp(empty) == 1  # a black frame: every method gives none


def test_facts_are_distinct():
    ms = list(methods.METHODS.values())
    for attr in ("label", "short", "colour"):
        values = [getattr(m, attr) for m in ms]
        assert len(set(values)) == len(values), attr
    assert all(m.kind in (methods.ONLINE_KIND, methods.OFFLINE_KIND, methods.RENDER_KIND)
               for m in ms)


def test_studies_and_reports_read_the_registry():
    from mi_tspenv.report import charts, pictures
    from mi_tspenv.studies import bench, experiment, stability

    lightsets = methods.names(methods.LIGHTSET_KINDS)
    assert bench.ONLINE + bench.OFFLINE == lightsets
    assert stability.METHODS == methods.names()
    assert experiment.LIGHTSET_METHODS == lightsets
    for name in lightsets:
        m = methods.info(name)
        assert (charts.COLOURS[name], charts.LABELS[name], pictures.SHORT[name]) == (
            m.colour, m.label, m.short)
    assert charts.ORDER[:3] == ("tsp", "tsp-strata", "mediancut")


def _literal_method_lists(path: Path) -> list[int]:
    """Lines of tuple/list/set literals of two or more method names and nothing else (a list
    of methods), ``__all__`` aside (module names)."""
    known = set(methods.METHODS)
    tree = ast.parse(path.read_text())
    exports = {id(n.value) for n in ast.walk(tree) if isinstance(n, ast.Assign)
               and any(isinstance(t, ast.Name) and t.id == "__all__" for t in n.targets)}
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Tuple, ast.List, ast.Set)) and id(node) not in exports:
            values = [e.value if isinstance(e, ast.Constant) else None for e in node.elts]
            if len(values) >= 2 and all(v in known for v in values):
                found.append(node.lineno)
    return found


def test_no_other_module_lists_the_methods():
    offenders = {}
    for path in PACKAGE.rglob("*.py"):
        if path.name == "methods.py" and path.parent == PACKAGE:
            continue
        lines = _literal_method_lists(path)
        if lines:
            offenders[str(path.relative_to(PACKAGE))] = lines
    assert offenders == {}
