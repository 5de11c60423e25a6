"""Tests of libLLVM discovery (mi_tspenv.llvm), Mitsuba variant selection and plugin
registration (mi_tspenv.render.variant, .plugins), the start-up hook, in either import order."""

from __future__ import annotations

import os
import subprocess
import sys
import types
import warnings
from pathlib import Path

import pytest

from mi_tspenv import llvm as V

SYSTEM_OLD_LLVM = next(
    (p for p in ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1",
                 "/usr/lib/x86_64-linux-gnu/libLLVM-14.so.1",
                 "/usr/lib/llvm-15/lib/libLLVM-15.so", "/usr/lib/llvm-14/lib/libLLVM-14.so")
     if os.path.isfile(p)),
    None,
)


def _fake(tmp_path: Path, name: str) -> str:
    p = tmp_path / name
    p.parent.mkdir(parents=True, exist_ok=True)
    p.write_bytes(b"\x7fELF fake")
    return str(p)


# -------------------------------------------------------------------------------- llvm_major


@pytest.mark.parametrize(
    ("name", "major"),
    [
        ("libLLVM-15.so.1", 15),
        ("libLLVM.so.23.1", 23),
        ("libLLVM-19.so", 19),
        ("libLLVM-14.0.6.so", 14),
        ("libLLVM-14.0.6.so.1", 14),
        ("libLLVM.so.18", 18),
        ("libLLVM-17git.so", 17),
        ("/usr/lib/llvm-16/lib/libLLVM.so", 16),
        ("/usr/lib/llvm-16/lib/libLLVM-16.so.1", 16),
    ],
)
def test_llvm_major_from_names(name, major):
    assert V.llvm_major(name) == major


def test_llvm_major_unknown(tmp_path):
    assert V.llvm_major(_fake(tmp_path, "libLLVM.so")) is None
    assert V.llvm_major(_fake(tmp_path, "lib/libLLVM.so")) is None
    # A directory name that merely contains "llvm-" and digits elsewhere does not count.
    assert V.llvm_major(str(tmp_path / "my-llvm-15x" / "libLLVM.so")) is None


def test_llvm_major_follows_symlinks(tmp_path):
    target = _fake(tmp_path, "libLLVM.so.21.1")
    link = tmp_path / "libLLVM.so"
    link.symlink_to(target)
    assert V.llvm_major(link) == 21


# ------------------------------------------------------------------------------ find_libllvm


def test_find_picks_first_usable_candidate(tmp_path):
    old = _fake(tmp_path, "libLLVM-15.so.1")
    new = _fake(tmp_path, "libLLVM-17.so")
    newer = _fake(tmp_path, "libLLVM.so.23.1")
    missing = str(tmp_path / "libLLVM-30.so")
    assert V.find_libllvm({}, [old, missing, new, newer]) == new
    assert V.find_libllvm({}, [old, missing]) is None
    assert V.find_libllvm({}, []) is None
    # Unknown versions are not trusted when searching.
    assert V.find_libllvm({}, [_fake(tmp_path, "x/libLLVM.so")]) is None


def test_find_default_search_order(tmp_path, monkeypatch):
    wheel = _fake(tmp_path, "wheel/libLLVM.so.23.1")
    system = _fake(tmp_path, "sys/libLLVM-18.so")
    monkeypatch.setattr(V, "_karellen_candidates", lambda: [wheel])
    monkeypatch.setattr(V, "_system_candidates", lambda: [system])
    assert V.find_libllvm({}) == wheel
    monkeypatch.setattr(V, "_karellen_candidates", lambda: [])
    assert V.find_libllvm({}) == system


def test_system_candidates_newest_first(monkeypatch):
    files = ["/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", "/usr/lib/llvm-19/lib/libLLVM.so",
             "/usr/lib/llvm-17/lib/libLLVM-17.so"]
    monkeypatch.setattr(V.glob, "glob", lambda pattern: files if "llvm-*" in pattern else [])
    assert V._system_candidates() == [files[1], files[2], files[0]]


def test_explicit_usable_path_is_honoured(tmp_path):
    explicit = _fake(tmp_path, "libLLVM-18.so")
    other = _fake(tmp_path, "libLLVM-20.so")
    assert V.find_libllvm({"DRJIT_LIBLLVM_PATH": explicit}, [other]) == explicit
    # An explicit file of unknown version is the user's call.
    unknown = _fake(tmp_path, "custom/libLLVM.so")
    assert V.find_libllvm({"DRJIT_LIBLLVM_PATH": unknown}, [other]) == unknown


@pytest.mark.parametrize("name", ["libLLVM-15.so.1", "libLLVM-14.so", "libLLVM.so.15"])
def test_explicit_old_path_is_refused(tmp_path, name):
    old = _fake(tmp_path, name)
    new = _fake(tmp_path, "libLLVM-19.so")
    with pytest.warns(RuntimeWarning, match="ignoring DRJIT_LIBLLVM_PATH"):
        assert V.find_libllvm({"DRJIT_LIBLLVM_PATH": old}, [old, new]) == new
    with pytest.warns(RuntimeWarning, match="older than 16"):
        assert V.find_libllvm({"DRJIT_LIBLLVM_PATH": old}, [old]) is None


def test_explicit_missing_path_is_refused(tmp_path):
    new = _fake(tmp_path, "libLLVM-19.so")
    with pytest.warns(RuntimeWarning, match="does not exist"):
        assert V.find_libllvm({"DRJIT_LIBLLVM_PATH": str(tmp_path / "gone.so")}, [new]) == new


# -------------------------------------------------------------------------- prepare_llvm_env


def test_prepare_env_before_drjit_import(tmp_path, monkeypatch):
    old = _fake(tmp_path, "libLLVM-15.so.1")
    new = _fake(tmp_path, "libLLVM-18.so")
    monkeypatch.delitem(sys.modules, "drjit", raising=False)
    monkeypatch.setattr(V, "_karellen_candidates", lambda: [new])
    monkeypatch.setattr(V, "_system_candidates", lambda: [old])
    env = {}
    assert V.prepare_llvm_env(env) == new
    assert env["DRJIT_LIBLLVM_PATH"] == new
    # An old explicit one is replaced ...
    env = {"DRJIT_LIBLLVM_PATH": old}
    with pytest.warns(RuntimeWarning):
        assert V.prepare_llvm_env(env) == new
    assert env["DRJIT_LIBLLVM_PATH"] == new
    # ... or removed when there is nothing better: Dr.Jit must never load it.
    monkeypatch.setattr(V, "_karellen_candidates", lambda: [])
    env = {"DRJIT_LIBLLVM_PATH": old}
    with pytest.warns(RuntimeWarning):
        assert V.prepare_llvm_env(env) is None
    assert "DRJIT_LIBLLVM_PATH" not in env


def test_prepare_env_after_drjit_import_does_nothing(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "drjit", types.ModuleType("drjit"))
    env = {"DRJIT_LIBLLVM_PATH": _fake(tmp_path, "libLLVM-15.so")}
    before = dict(env)
    assert V.prepare_llvm_env(env) is None
    assert env == before


# ------------------------------------------------------------------ loaded version, choosing


def _fake_drjit(version):
    dr = types.ModuleType("drjit")

    def llvm_version():
        if isinstance(version, Exception):
            raise version
        return version

    dr.detail = types.SimpleNamespace(llvm_version=llvm_version)
    return dr


@pytest.mark.parametrize(
    ("version", "major", "usable"),
    [((15, 0, 6), 15, False), ((23, 1, 4), 23, True), ((16, 0, 0), 16, True),
     ((-1, -1, -1), None, False), (RuntimeError("no backend"), None, False)],
)
def test_loaded_llvm_major(monkeypatch, version, major, usable):
    monkeypatch.setitem(sys.modules, "drjit", _fake_drjit(version))
    assert V.loaded_llvm_major() == major
    assert V.llvm_usable() is usable


def test_loaded_llvm_major_without_drjit(monkeypatch):
    monkeypatch.delitem(sys.modules, "drjit", raising=False)
    assert V.loaded_llvm_major() is None


def test_choose_variant():
    from mi_tspenv.render.variant import choose_variant

    both = ["scalar_rgb", "scalar_spectral", "llvm_ad_rgb", "cuda_ad_rgb"]
    lib = "/opt/libLLVM-18.so"
    assert choose_variant(both, lib) == "llvm_ad_rgb"
    assert choose_variant(both, None) == "scalar_rgb"
    assert choose_variant(["scalar_rgb"], lib) == "scalar_rgb"
    # Once Dr.Jit is imported, what it loaded decides.
    assert choose_variant(both, lib, loaded_major=15) == "scalar_rgb"
    assert choose_variant(both, None, loaded_major=23) == "llvm_ad_rgb"
    assert choose_variant(both, lib, drjit_imported=True) == "scalar_rgb"
    assert choose_variant(iter(both), lib, 16, True) == "llvm_ad_rgb"
    with pytest.raises(RuntimeError, match="neither"):
        choose_variant(["cuda_ad_rgb"], None)


def test_ensure_variant_keeps_the_users_choice(monkeypatch):
    import mitsuba as mi

    from mi_tspenv.render import variant as RV

    calls = []
    monkeypatch.setattr(mi, "variant", lambda: "llvm_ad_rgb")
    monkeypatch.setattr(RV, "llvm_usable", lambda: False)
    monkeypatch.setattr(RV, "set_variant", lambda name=None: calls.append(name) or name)
    with pytest.warns(RuntimeWarning, match="would abort"):
        assert RV.ensure_variant() == "scalar_rgb"
    assert calls == ["scalar_rgb"]
    calls.clear()
    monkeypatch.setattr(RV, "llvm_usable", lambda: True)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert RV.ensure_variant() == "llvm_ad_rgb"
    monkeypatch.setattr(mi, "variant", lambda: "scalar_spectral")
    assert RV.ensure_variant() == "scalar_spectral"
    assert calls == []
    monkeypatch.setattr(mi, "variant", lambda: None)
    assert RV.ensure_variant() is None  # the stand-in set_variant(None) returns its argument
    assert calls == [None]


def test_set_variant_refuses_llvm_without_usable_llvm(monkeypatch):
    from mi_tspenv.render import variant as RV

    monkeypatch.setattr(RV, "llvm_usable", lambda: False)
    with pytest.raises(RuntimeError, match="cannot run"):
        RV.set_variant("llvm_ad_rgb")


# ------------------------------------------------------------------------------ subprocesses

_CHILD = """
import os, sys
{pre}
import mi_tspenv, mitsuba as mi, drjit as dr
v = mi.variant()
if v.startswith("llvm"):
    # The kernel that aborts a process holding libLLVM <= 15 ("Cannot select ... fmaximum").
    x = dr.maximum(mi.Float([1.0, 3.0]), mi.Float([2.0, 2.0]))
    assert list(x) == [2.0, 3.0], x
print("VARIANT", v)
print("LIB", os.environ.get("DRJIT_LIBLLVM_PATH"))
"""


def _run_child(pre: str = "", **env_extra) -> tuple[str, str | None]:
    env = {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}
    env.update(env_extra)
    proc = subprocess.run([sys.executable, "-c", _CHILD.format(pre=pre)], env=env,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lines = dict(line.split(" ", 1) for line in proc.stdout.splitlines() if " " in line)
    assert lines["VARIANT"] in ("llvm_ad_rgb", "scalar_rgb")
    return lines["VARIANT"], (None if lines["LIB"] == "None" else lines["LIB"])


def _env_without_var() -> dict[str, str]:
    return {k: v for k, v in os.environ.items() if k != "DRJIT_LIBLLVM_PATH"}


def test_import_without_env_var_never_aborts():
    variant, lib = _run_child()
    found = V.find_libllvm(_env_without_var())
    if found is not None:
        # A usable libLLVM exists: it must be the one Dr.Jit got, and the LLVM variant used.
        assert variant == "llvm_ad_rgb"
        assert lib is not None and (V.llvm_major(lib) or 0) >= V.MIN_LLVM_MAJOR
    else:
        assert variant == "scalar_rgb"


def test_import_with_old_explicit_llvm_never_uses_it(tmp_path):
    old = SYSTEM_OLD_LLVM or _fake(tmp_path, "libLLVM-15.so.1")
    variant, lib = _run_child(DRJIT_LIBLLVM_PATH=old)
    assert lib != old
    if variant == "llvm_ad_rgb":
        assert lib is not None and (V.llvm_major(lib) or 0) >= V.MIN_LLVM_MAJOR


def test_import_after_drjit_never_aborts():
    """Dr.Jit imported first (it loads libLLVM then): the loaded version decides."""
    variant, _ = _run_child(pre="import drjit")
    # The child checked that an LLVM variant, when chosen, runs the aborting kernel.
    assert variant in ("llvm_ad_rgb", "scalar_rgb")


# ------------------------------------------------- import order, the user's variant, plugins

REPO = Path(__file__).resolve().parents[1]

_MITSUBA_FIRST = """
import os, site, sys
del os.environ["MI_TSPENV_NO_STARTUP"]  # it kept an installed copy of the hook from running
if {hook!r}:
    site.addsitedir({pth_dir!r})  # what Python does with site-packages at start-up
assert "mi_tspenv" not in sys.modules and "drjit" not in sys.modules
import mitsuba as mi, drjit as dr
mi.set_variant("llvm_ad_rgb")
# The kernel that aborts a process holding libLLVM <= 15 ("Cannot select ... fmaximum").
assert list(dr.maximum(mi.Float([1.0, 3.0]), mi.Float([2.0, 2.0]))) == [2.0, 3.0]
import mi_tspenv
assert mi.variant() == "llvm_ad_rgb", mi.variant()  # the user's choice is kept
scene = mi.load_dict({{
    "type": "scene", "integrator": {{"type": "manylights"}},
    "sensor": {{"type": "perspective", "film": {{"type": "hdrfilm", "width": 8, "height": 8}}}},
    "env": {{"type": "tspenvmap", "filename": "tiny"}},
    "ball": {{"type": "sphere", "center": [0, 0, 4]}},
}})
import numpy as np
img = np.array(mi.render(scene, spp=1))
assert np.isfinite(img).all() and img.max() > 0, img.max()
mi.set_variant("scalar_rgb")  # plugins in every variant set later
mi.load_dict({{"type": "tspenvmap", "filename": "tiny"}})
mi.load_dict({{"type": "manylights"}})
print("LIB", os.environ.get("DRJIT_LIBLLVM_PATH"))
"""


def _run_mitsuba_first(tmp_path: Path, hook: bool) -> subprocess.CompletedProcess:
    pth_dir = tmp_path / "site"
    pth_dir.mkdir()
    (pth_dir / "mi_tspenv_startup.pth").write_text((REPO / "mi_tspenv_startup.pth").read_text())
    env = _env_without_var()
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    env["MI_TSPENV_NO_STARTUP"] = "1"  # an installed copy of the hook must not run at start-up
    code = _MITSUBA_FIRST.format(hook=hook, pth_dir=str(pth_dir))
    return subprocess.run([sys.executable, "-c", code], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=300)


def test_mitsuba_imported_first_runs_llvm_with_the_startup_hook(tmp_path):
    """``import mitsuba`` before ``mi_tspenv``, then ``set_variant("llvm_ad_rgb")`` and a
    render: the start-up hook (the .pth file the package installs) hands Dr.Jit a libLLVM it
    can run with, before any import."""
    if V.find_libllvm(_env_without_var()) is None:
        pytest.skip("no libLLVM >= 16 on this machine (karellen-llvm-core is not installed)")
    proc = _run_mitsuba_first(tmp_path, hook=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    lib = proc.stdout.split("LIB ", 1)[1].strip()
    assert (V.llvm_major(lib) or 0) >= V.MIN_LLVM_MAJOR


@pytest.mark.skipif(SYSTEM_OLD_LLVM is None, reason="no libLLVM <= 15 here to abort Dr.Jit")
def test_mitsuba_imported_first_aborts_without_the_startup_hook(tmp_path):
    """The premise of the test above: without the hook, on a system whose libLLVM is 15 or
    older (Debian 12), the same program dies in Dr.Jit's first LLVM kernel."""
    proc = _run_mitsuba_first(tmp_path, hook=False)
    assert proc.returncode != 0
    assert "LLVM ERROR" in proc.stderr or "Cannot select" in proc.stderr, proc.stderr[-2000:]


def test_variant_set_before_import_is_kept_and_plugins_follow_every_variant():
    code = """
import mitsuba as mi
mi.set_variant("scalar_spectral")
import mi_tspenv
assert mi.variant() == "scalar_spectral", mi.variant()
mi.load_dict({"type": "manylights"})
mi.set_variant("scalar_rgb")
mi.load_dict({"type": "tspenvmap", "filename": "tiny"})
mi.load_dict({"type": "manylights"})
print("OK")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0 and "OK" in proc.stdout, proc.stderr[-3000:]


def test_mi_tspenv_imported_first_sets_up_mitsuba_when_it_is_imported():
    code = """
import sys
import mi_tspenv
assert "mitsuba" not in sys.modules and "drjit" not in sys.modules
import mitsuba as mi
assert mi.variant() in ("llvm_ad_rgb", "scalar_rgb"), mi.variant()
mi.load_dict({"type": "tspenvmap", "filename": "tiny"})
mi.load_dict({"type": "manylights"})
print("OK")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=240)
    assert proc.returncode == 0 and "OK" in proc.stdout, proc.stderr[-3000:]
