"""Run a function once a module is imported, whoever imports it (a post-import hook).

``mi_tspenv`` itself never imports Mitsuba: the core is plain numpy. But a user who imports
``mi_tspenv`` and then Mitsuba expects a working variant and this package's plugins. So
:func:`call_when_imported` runs :func:`mi_tspenv.render.plugins.activate` at once when
``mitsuba`` is already imported, or else right after ``import mitsuba`` has run, from a finder on
``sys.meta_path`` that wraps the module loader's ``exec_module``. Standard library only.
"""

from __future__ import annotations

import importlib.abc
import importlib.machinery
import importlib.util
import sys
import warnings
from collections.abc import Callable, Sequence
from types import ModuleType


class _PostImportFinder(importlib.abc.MetaPathFinder):
    """Finds nothing itself: hands back the real spec of ``name`` with a loader that calls
    ``callback`` after the module ran, then leaves ``sys.meta_path``."""

    def __init__(self, name: str, callback: Callable[[], None]) -> None:
        self.name = name
        self.callback = callback
        self._searching = False

    def find_spec(self, fullname: str, path: Sequence[str] | None = None,
                  target: ModuleType | None = None) -> importlib.machinery.ModuleSpec | None:
        if fullname != self.name or self._searching:
            return None
        self._searching = True  # the real finders, after this one
        try:
            spec = importlib.util.find_spec(fullname)
        finally:
            self._searching = False
        if spec is None or spec.loader is None or not hasattr(spec.loader, "exec_module"):
            return spec
        run = spec.loader.exec_module

        def exec_module(module: ModuleType) -> None:
            run(module)
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            _call(self.callback, self.name)

        spec.loader.exec_module = exec_module  # this spec's own loader object
        return spec


def _call(callback: Callable[[], None], name: str) -> None:
    try:
        callback()
    except Exception as e:  # noqa: BLE001 - never break the user's import
        warnings.warn(f"mi_tspenv: set-up after importing {name} failed: {e}", RuntimeWarning,
                      stacklevel=3)


def call_when_imported(name: str, callback: Callable[[], None]) -> None:
    """Call ``callback()`` now if module ``name`` is imported, else right after its import.

    Parameters
    ----------
    name
        A top-level module name (``"mitsuba"``).
    callback
        Called once, with no argument; an exception it raises becomes a ``RuntimeWarning``, so
        the import itself never fails because of it.
    """
    if name in sys.modules:
        _call(callback, name)
        return
    if not any(isinstance(f, _PostImportFinder) and f.name == name for f in sys.meta_path):
        sys.meta_path.insert(0, _PostImportFinder(name, callback))
