"""The study's render folders: resumed by the run folder's rules (never cleared), renders
through the render loop, every file under ``--out``."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mi_tspenv.studies.experiment import QUICK, combo_name

TINY = replace(QUICK, name="tiny", n_frames=2, film=(12, 12), env_res=(32, 16), budgets=(1.0,),
               methods=("tsp", "mediancut"), budget_modes=("frame",), strata=True,
               envmap=True, ref_spp=8, figure_frames=())


def _render(cfg, root: Path):
    import mi_tspenv  # noqa: F401 - variant and plugins
    from mi_tspenv.studies.experiment import load_frames, render_combo, sample_study

    frames = load_frames("flame", cfg)
    sampled = sample_study(frames, cfg, log=lambda _: None)
    return render_combo("flame", "spheres.xml", frames, sampled, cfg, root, log=lambda _: None)


def _files(root: Path) -> dict[str, int | str]:
    """Each file's modification time (``run.json``: its text, written again on a rerun)."""
    return {str(p.relative_to(root)): p.read_text() if p.name == "run.json"
            else p.stat().st_mtime_ns for p in root.rglob("*") if p.is_file()}


def test_rerun_skips_done_frames_and_never_deletes_earlier_ones(tmp_path):
    from mi_tspenv.runfolder import RunMismatch

    root = tmp_path / "renders" / "flame-spheres"
    runs = _render(TINY, root)
    names = {p.name for p in runs}
    assert {"tsp-lights-x1", "mediancut-lights-x1", "tsp-strata-x1", "envmap-fixed-x1",
            "envmap-frame-x1", "pixels"} <= names
    js = json.loads((root / "tsp-lights-x1" / "frame_0001.json").read_text())
    assert {"frame", "lights", "sample_ms", "sampler_ms", "render_ms", "spp", "seed",
            "key"} <= set(js)
    before = _files(root)
    assert len(before) > 20
    # the same study again: every frame complete, nothing written again
    _render(TINY, root)
    assert _files(root) == before
    # other parameters into the same folders: refused, every earlier file kept as it was
    with pytest.raises(RunMismatch, match="other parameters"):
        _render(replace(TINY, ref_spp=16), root)
    assert _files(root) == before
    # a frame made from another light set: refused, not overwritten nor deleted
    marker = root / "tsp-lights-x1" / "frame_0001.json"
    info = json.loads(marker.read_text())
    marker.write_text(json.dumps({**info, "key": "0" * 32}))
    changed = _files(root)
    with pytest.raises(RunMismatch, match="other input"):
        _render(TINY, root)
    assert _files(root) == changed


def test_combo_name_is_one_path_component():
    assert combo_name("flame", "grace_flame.xml") == "flame-grace_flame"
    for spec in ("/data/capture/f_%04d.exr", "../frames", "frames/", "a b/c.hdr", ".."):
        name = combo_name(spec, "spheres.xml")
        assert "/" not in name and name not in (".", "..") and name.endswith("-spheres")
    assert combo_name("/a/f_%04d.exr", "s.xml") != combo_name("/b/f_%04d.exr", "s.xml")


def test_combos_with_a_path_write_nothing_outside_out(tmp_path):
    """``--combos /abs/f_%04d.exr:scene``: the render folders go under ``--out`` (they went
    next to the input frames)."""
    from mi_tspenv.cli.experiment import main
    from mi_tspenv.frameio import write_exr
    from mi_tspenv.sequence import load_sequence

    frames_dir = tmp_path / "capture"
    frames_dir.mkdir()
    seq = load_sequence("flame", (32, 16), n_frames=2)
    for t in range(2):
        write_exr(frames_dir / f"f_{t:04d}.exr", np.asarray(seq[t]))
    inputs = _files(frames_dir)
    out, results = tmp_path / "out", tmp_path / "results"
    spec = str(frames_dir / "f_%04d.exr")
    assert main(["--quick", "--combos", f"{spec}:spheres.xml", "--frames", "2", "--res",
                 "12x12", "--env-res", "32x16", "--budgets", "1", "--ref-spp", "8",
                 "--out", str(out), "--results", str(results)]) == 0
    assert _files(frames_dir) == inputs
    assert sorted(p.name for p in tmp_path.iterdir()) == ["capture", "out", "results"]
    (combo,) = (out / "renders").iterdir()
    assert (combo / "reference" / "frame_0001.exr").is_file()
