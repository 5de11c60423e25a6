"""The sample pass (:mod:`mi_tspenv.sample_pass`): checkpoints every K frames, and renders that
read what it stored without sampling."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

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


# -- the key manifest: a shard of frames A:B reads those frames only ---------------------------


def _files(folder: Path, n: int, h: int = 8) -> str:
    """``n`` small frames ``f_%04d.exr`` in ``folder``; returns their pattern."""
    from mi_tspenv.frameio import write_exr

    rng = np.random.default_rng(1)
    for i in range(n):
        f = rng.random((h, 2 * h, 3), dtype=np.float32) * 0.2
        f[rng.integers(h), rng.integers(2 * h)] = 40.0 + 5 * i
        write_exr(folder / f"f_{i:04d}.exr", f)
    return str(folder / "f_%04d.exr")


def _count_reads(monkeypatch) -> tuple[list[int], list[int]]:
    """Frame files read (their index) and digests taken, from now on."""
    import mi_tspenv.sequence as sequence
    import mi_tspenv.store as store

    reads, digests = [], []
    read, digest = sequence.read_frame, store.frame_digest
    monkeypatch.setattr(sequence, "read_frame",
                        lambda path: reads.append(int(Path(path).stem[2:])) or read(path))
    monkeypatch.setattr(store, "frame_digest", lambda f: digests.append(1) or digest(f))
    return reads, digests


def test_a_shard_reads_and_digests_only_its_own_frames(tmp_path, monkeypatch):
    from mi_tspenv.render.loop import RenderConfig, render_sequence

    (tmp_path / "frames").mkdir()
    spec, store = _files(tmp_path / "frames", 24), str(tmp_path / "store")
    assert sample_pass(SampleConfig(spec, env_resolution=(16, 8), store=store)).written == 24
    assert len(list((tmp_path / "store" / "manifests").glob("*.json"))) == 1
    reads, digests = _count_reads(monkeypatch)
    again = sample_pass(SampleConfig(spec, env_resolution=(16, 8), store=store, start=20,
                                     stop=24))  # what the farm runs before rendering 20:24
    assert (again.computed, again.frames) == (0, 4)
    assert sorted(set(reads)) == [20, 21, 22, 23] and len(digests) == 4
    reads.clear(), digests.clear()
    cfg = RenderConfig(scene=str(ROOT / "scenes" / "spheres.xml"), out=str(tmp_path / "out"),
                       sequence=spec, frames=(20, 24), env_resolution=(16, 8),
                       resolution=(8, 6), spp=1, cache_dir=store)
    assert render_sequence(cfg)["rendered"] == 4
    assert sorted(set(reads)) == [20, 21, 22, 23] and len(digests) == 4
    for t in range(20, 24):  # the keys found what the pass stored: nothing sampled
        assert json.loads((tmp_path / "out" / f"frame_{t:04d}.json").read_text())["from_cache"]


def test_a_changed_earlier_frame_is_not_trusted_to_the_manifest(tmp_path):
    import os

    from mi_tspenv import load_sequence
    from mi_tspenv.frameio import write_exr
    from mi_tspenv.store import LightStore, SequenceKeys, config_key, manifest_id

    (tmp_path / "frames").mkdir()
    spec, store = _files(tmp_path / "frames", 8), LightStore(tmp_path / "store")
    sample_pass(SampleConfig(spec, store=str(store.root)))
    seq = load_sequence(spec)
    config = config_key("tsp", {}, 0)
    manifest = store.get_manifest(manifest_id(config, seq))
    assert [e[1] for e in manifest] == [SequenceKeys(seq, config).key(t) for t in range(8)]
    trusted = SequenceKeys(seq, config, manifest=manifest)
    assert trusted.key(6) == manifest[6][1] and trusted.reads == [6]
    # frame 2 rewritten with other pixels, its modification time put back: not trusted
    path = tmp_path / "frames" / "f_0002.exr"
    st = path.stat()
    write_exr(path, np.ones((8, 16, 3), np.float32))
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    seq = load_sequence(spec)
    keys = SequenceKeys(seq, config, manifest=manifest)
    assert keys.key(6) == SequenceKeys(seq, config).key(6) != manifest[6][1]
    assert keys.reads == [1, 2, 3, 4, 5, 6]  # frame 1's key still from the manifest
    # a malformed manifest is no manifest
    bad = store.manifest_path(manifest_id(config, seq))
    bad.write_text(json.dumps({"format": 1, "frames": [["a", "b", ["x", 1, 2]]]}))
    assert store.get_manifest(manifest_id(config, seq)) is None
