"""One render driver (issue 14 part 2): the studies render through ``render.loop`` in memory,
hand light sets to the emitter only through ``set_frame_lights``, and write no temporary
render folders."""

from __future__ import annotations

import ast
import tempfile
from pathlib import Path

import numpy as np
import pytest

from mi_tspenv.frameio import read_frame
from mi_tspenv.render.loop import RenderConfig, render_frames, render_sequence

ROOT = Path(__file__).resolve().parents[1]
STUDIES = ROOT / "mi_tspenv" / "studies"
#: The emitter's state that only its own methods set.
EMITTER_STATE = {"lights", "frame_index", "sequence", "frame_lights", "frame_image"}


def _cfg(out, **kw) -> RenderConfig:
    return RenderConfig(scene=str(ROOT / "scenes" / "spheres.xml"), out=out, sequence="flame",
                        n_frames=3, env_resolution=(32, 16), resolution=(12, 8), spp=1,
                        cache_dir="none", **kw)


def test_frames_in_memory_are_the_files_render_sequence_writes(tmp_path):
    render_sequence(_cfg(str(tmp_path / "seq")))
    frames = list(render_frames(_cfg(None)))
    assert [t for t, _, _ in frames] == [0, 1, 2]
    for t, image, info in frames:
        assert np.array_equal(image, read_frame(tmp_path / "seq" / f"frame_{t:04d}.exr"))
        assert info["frame"] == t and info["lights"] > 0
    with pytest.raises(ValueError, match="out"):
        render_sequence(_cfg(None))


def test_light_set_only_reaches_the_integrator_and_the_run_key(tmp_path):
    (_, plain, _), = render_frames(_cfg(None, frames=(1, 2)))
    (_, alone, _), = render_frames(_cfg(None, frames=(1, 2),
                                        integrator_props={"light_set_only": True}))
    assert not np.array_equal(plain, alone)  # spheres.xml has glossy lobes: MIS differs
    render_sequence(_cfg(str(tmp_path / "a"), frames=(0, 1)))
    with pytest.raises(ValueError, match="integrator_props"):
        render_sequence(_cfg(str(tmp_path / "a"), frames=(0, 1),
                             integrator_props={"light_set_only": True}))


def test_stability_renders_in_memory(tmp_path, monkeypatch):
    from mi_tspenv.studies.stability import render_frames as stability_frames

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    images = stability_frames("flame", "mediancut", 2, (32, 16), (8, 8), 1)
    assert len(images) == 2 and images[0].shape == (8, 8, 3)
    assert list(tmp_path.iterdir()) == []  # no folder written and read back


def _emitter_state_writes(path: Path) -> list[str]:
    """``x.lights = ...``-like assignments to the emitter's own state in a module."""
    found = []
    for node in ast.walk(ast.parse(path.read_text())):
        targets = node.targets if isinstance(node, ast.Assign) else (
            [node.target] if isinstance(node, (ast.AugAssign, ast.AnnAssign)) else [])
        for t in targets:
            for a in ast.walk(t):
                if (isinstance(a, ast.Attribute) and a.attr in EMITTER_STATE
                        and not (isinstance(a.value, ast.Name) and a.value.id == "self")):
                    found.append(f"{path.name}:{node.lineno}: .{a.attr} =")
    return found


def test_studies_never_set_the_emitters_state():
    """A light set reaches the emitter through ``set_frame_lights`` alone."""
    assert [w for p in sorted(STUDIES.glob("*.py")) for w in _emitter_state_writes(p)] == []


def test_the_scan_sees_a_patched_emitter(tmp_path):
    bad = tmp_path / "bad.py"
    bad.write_text("def f(env, lights):\n    env.lights = lights\n    env.frame_index = -1\n")
    assert _emitter_state_writes(bad) == ["bad.py:2: .lights =", "bad.py:3: .frame_index ="]
