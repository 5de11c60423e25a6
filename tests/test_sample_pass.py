"""The sample pass (:mod:`mi_tspenv.sample_pass`): checkpoints every K frames, and renders that
read what it stored without sampling."""

from __future__ import annotations

import json
from pathlib import Path

from mi_tspenv.cli import render_seq, sample_seq
from mi_tspenv.lightstore import SequenceStore
from mi_tspenv.sample_pass import SampleConfig, open_store, sample_pass

ROOT = Path(__file__).resolve().parents[1]


def test_checkpoints_every_k_frames_and_at_the_end(tmp_path, monkeypatch):
    saves = []
    real = SequenceStore.save_checkpoint
    monkeypatch.setattr(SequenceStore, "save_checkpoint",
                        lambda self, nxt, s: saves.append(nxt) or real(self, nxt, s))
    cfg = SampleConfig("flame", env_resolution=(32, 16), n_frames=7, store=str(tmp_path),
                       checkpoint_every=3)
    res = sample_pass(cfg)
    assert saves == [3, 6, 7] and res.checkpoints == 3
    assert (res.written, res.computed, res.resumed_from, res.frames) == (7, 7, 0, 7)
    again = sample_pass(cfg)  # everything stored: nothing stepped, nothing written
    assert (again.written, again.computed, again.checkpoints) == (0, 0, 0)


def test_a_longer_pass_resumes_and_a_lost_frame_is_recomputed(tmp_path):
    cfg = SampleConfig("flame", env_resolution=(32, 16), n_frames=8, store=str(tmp_path),
                       stop=5, checkpoint_every=2)
    sample_pass(cfg)
    store = open_store(cfg)
    assert store.load_checkpoint()[0] == 5
    res = sample_pass(SampleConfig(**{**cfg.__dict__, "stop": 7}))
    assert (res.resumed_from, res.computed, res.written) == (5, 2, 2)
    # a frame lost before the checkpoint: the pass starts over and rewrites only that frame
    ref = store.load(4)
    stamp = store.path(3).stat().st_mtime_ns
    store.path(4).unlink()
    res = sample_pass(SampleConfig(**{**cfg.__dict__, "stop": 8}))
    assert (res.resumed_from, res.computed, res.written) == (0, 8, 2)
    assert store.path(3).stat().st_mtime_ns == stamp
    assert (store.load(4).lights.ids == ref.lights.ids).all()


def test_renders_read_the_store_the_pass_filled(tmp_path):
    store = str(tmp_path / "store")
    assert sample_seq.main(["--sequence", "flame", "--n-frames", "6", "--env-res", "32x16",
                            "--cache-dir", store, "--quiet"]) == 0
    out = tmp_path / "out"
    assert render_seq.main(["--scene", str(ROOT / "scenes" / "spheres.xml"), "--sequence",
                            "flame", "--n-frames", "6", "--env-res", "32x16", "--res", "8x6",
                            "--spp", "1", "--frames", "3:6", "--cache-dir", store, "--out",
                            str(out), "--quiet"]) == 0
    for t in range(3, 6):
        info = json.loads((out / f"frame_{t:04d}.json").read_text())
        assert info["from_cache"] is True, f"frame {t} was sampled again"
