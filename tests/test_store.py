"""The light-set store and sampler state (issue 13): no pickle, content keys, checkpoints, size.

Every case of the issue is reproduced here first: a planted pickle must not run (through
``render_seq``, a plain ``mi.load_file`` of a scene naming a cache folder and ``sample_seq``); a
frame rewritten in place with the same size and time must miss the store; a byte-identical copy
of a sequence elsewhere must hit it; every module that decides a light set is in the key.
"""

from __future__ import annotations

import io
import json
import os
import pickle
import warnings
from pathlib import Path

import numpy as np
import pytest

import mi_tspenv
from mi_tspenv import state as state_mod
from mi_tspenv.cli import render_seq, sample_seq
from mi_tspenv.store import (
    LightStore,
    SequenceKeys,
    SequenceLights,
    code_files,
    config_key,
)

ROOT = Path(__file__).resolve().parents[1]
SPHERES = ROOT / "scenes" / "spheres.xml"
ONLINE = ("tsp", "mediancut", "sis", "hsw", "q2tree")


class _Payload:
    """Unpickling this creates ``marker``: proof that a pickle ran."""

    def __init__(self, marker: Path) -> None:
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _plant(path: Path, marker: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps({"next": 1, "sampler": _Payload(marker)}))


def _raw_exr(path: Path, frame: np.ndarray) -> None:
    """An uncompressed EXR: every frame of one resolution has the same file size."""
    import OpenEXR

    header = {"compression": OpenEXR.NO_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, {"RGB": np.ascontiguousarray(frame, np.float32)}) as f:
        f.write(str(path))


def _frames(tmp_path: Path, n: int = 4, h: int = 8, seed: int = 0, name: str = "seq",
            first: int = 0) -> Path:
    folder = tmp_path / name
    folder.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(seed)
    for i in range(n):
        f = rng.random((h, 2 * h, 3), dtype=np.float32) * 0.2
        f[rng.integers(h), rng.integers(2 * h)] = 40.0 + 10 * i
        _raw_exr(folder / f"f_{first + i:04d}.exr", f)
    return folder


def _npz(arrays: dict) -> dict:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as data:
        return {k: data[k] for k in data.files}


# -- sampler state -----------------------------------------------------------------------------


@pytest.mark.parametrize("method", ONLINE)
def test_state_round_trip_continues_bit_for_bit(method):
    seq = mi_tspenv.load_sequence("flame", (64, 32), n_frames=9)
    budget = None if method == "tsp" else 12
    a, b = mi_tspenv.OnlineSampler(method), mi_tspenv.OnlineSampler(method)
    for t in range(4):
        a.step(seq[t], n_lights=budget)
        b.step(seq[t], n_lights=budget)
    restored = state_mod.from_state(_npz(state_mod.get_state(a)), method, {})
    assert restored is not a and state_mod.states_equal(restored, a)
    for t in range(4, 9):
        x, y = restored.step(seq[t], n_lights=budget), b.step(seq[t], n_lights=budget)
        for field in ("ids", "directions", "power", "solid_angle"):
            np.testing.assert_array_equal(getattr(x.lights, field), getattr(y.lights, field))
        np.testing.assert_array_equal(x.labels, y.labels)


def test_state_walks_new_fields_generically(monkeypatch):
    """A field the sampler did not have before (as the tsp work adds them) needs no code."""
    from mi_tspenv.tsp.sampler import TSPSampler

    init = TSPSampler.__init__

    def with_extra(self, **params):
        init(self, **params)
        self.extra = None

    monkeypatch.setattr(TSPSampler, "__init__", with_extra)
    s = mi_tspenv.OnlineSampler("tsp")
    s.step(mi_tspenv.load_sequence("flame", (32, 16), n_frames=1)[0])
    shared = np.arange(3)
    s._impl.extra = {(1, 2): [shared, np.float32(2.5), frozenset({3}), -0.0, float("nan")],
                     "again": shared, 10**30: (True, None, "s")}
    back = state_mod.from_state(_npz(state_mod.get_state(s)), "tsp", {})._impl.extra
    item = back[(1, 2)]
    assert np.array_equal(item[0], shared) and item[0] is back["again"]  # still shared
    assert type(item[1]) is np.float32 and item[1] == np.float32(2.5)
    assert item[2] == frozenset({3}) and str(item[3]) == "-0.0" and np.isnan(item[4])
    assert back[10**30] == (True, None, "s")


def _tree(arrays: dict) -> dict:
    return json.loads(str(arrays["__tree__"]))


def _with_tree(arrays: dict, tree: dict) -> dict:
    return {**arrays, "__tree__": np.array(json.dumps(tree))}


def test_state_refuses_foreign_classes_and_bad_arrays():
    s = mi_tspenv.OnlineSampler("sis")
    s.step(mi_tspenv.load_sequence("flame", (32, 16), n_frames=1)[0], n_lights=4)
    good = _npz(state_mod.get_state(s))
    state_mod.from_state(good, "sis", {})
    bad_cases = []
    for cls in ("os:system", "builtins:object", "subprocess:Popen", "mi_tspenv.state:StateError",
                "mi_tspenv.methods:OnlineSampler", "mi_tspenv.baselines.mediancut:"
                "MedianCut", "mi_tspenv.not_loaded:X",
                "mi_tspenv.methods:__class__"):
        tree = _tree(good)
        tree["root"]["object"] = cls
        bad_cases.append(_with_tree(good, tree))
    tree = _tree(good)
    tree["method"] = "mediancut"
    bad_cases.append(_with_tree(good, tree))
    tree = _tree(good)
    tree["root"]["fields"].append(["surprise", 1])  # not an attribute of this version
    bad_cases.append(_with_tree(good, tree))
    name = next(k for k in good if k != "__tree__")
    bad_cases.append({**good, name: good[name].astype(np.float16)})  # dtype not as recorded
    bad_cases.append({**good, name: np.zeros((3, 3, 3))})  # shape not as recorded
    bad_cases.append({**good, "a999": np.zeros(1)})  # an array outside the tree
    bad_cases.append({**good, "__tree__": np.array("{not json")})
    for case in bad_cases:
        with pytest.raises(state_mod.StateError):
            state_mod.from_state(case, "sis", {})
    with pytest.raises(state_mod.StateError):
        state_mod.get_state(type("S", (), {"method": "x", "_impl": lambda: 0})())


def test_load_state_never_unpickles(tmp_path):
    marker = tmp_path / "ran"
    for name, content in (("pickle.npz", pickle.dumps(_Payload(marker))),):
        path = tmp_path / name
        path.write_bytes(content)
        with pytest.warns(UserWarning, match="ignoring sampler state"):
            assert state_mod.load_state(path, "tsp", {}) is None
    # an npz holding an object array (pickled inside the zip)
    obj = np.empty(1, dtype=object)
    obj[0] = _Payload(marker)
    np.savez(tmp_path / "obj.npz", __tree__=np.array("{}"), __meta__=np.array("{}"), a0=obj)
    with pytest.warns(UserWarning, match="ignoring sampler state"):
        assert state_mod.load_state(tmp_path / "obj.npz", "tsp", {}) is None
    # a state whose tree is not a dict (the "non-dict state file"), or holds garbage
    for tree in ("[1, 2]", '"text"', '{"format": 1, "method": "tsp", "root": [1]}'):
        np.savez(tmp_path / "odd.npz", __tree__=np.array(tree), __meta__=np.array("{}"))
        with pytest.warns(UserWarning, match="ignoring sampler state"):
            assert state_mod.load_state(tmp_path / "odd.npz", "tsp", {}) is None
    assert not marker.exists()


# -- planted pickles through every entry point -------------------------------------------------


def test_planted_pickle_does_not_run_through_render_seq(tmp_path, capsys):
    folder = _frames(tmp_path)
    seq = mi_tspenv.load_sequence(str(folder / "f_%04d.exr"), (16, 8))
    marker = tmp_path / "ran"
    store = LightStore(tmp_path / "cache")
    keys = SequenceKeys(seq, config_key("tsp", {}, 0))
    for t in range(len(seq)):  # every file the store could open, a pickle
        _plant(store.checkpoint_path(keys.key(t)), marker)
        _plant(store.entry_path(keys.key(t)), marker)
    for old in ("state.pkl", "tsp-0123456789abcdef/state.pkl"):  # the former layout's names
        _plant(store.root / old, marker)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        status = render_seq.main(["--scene", str(SPHERES), "--sequence",
                                  str(folder / "f_%04d.exr"), "--env-res", "16x8", "--res",
                                  "8x6", "--spp", "1", "--frames", "2:4", "--out",
                                  str(tmp_path / "out"), "--cache-dir", str(store.root),
                                  "--quiet"])
    assert status == 0, capsys.readouterr().err
    assert not marker.exists()
    assert store.get(keys.key(3)) is not None  # recomputed and rewritten as a valid entry


def test_scene_file_does_not_choose_the_cache_dir(tmp_path, monkeypatch):
    import mitsuba as mi

    folder = _frames(tmp_path, n=2)
    planted = tmp_path / "planted"
    marker = tmp_path / "ran"
    _plant(planted / "state.pkl", marker)
    monkeypatch.setenv("MI_TSPENV_CACHE", str(tmp_path / "mine"))
    monkeypatch.delenv("MI_TSPENV_TRUST_SCENE_CACHE", raising=False)
    scene = tmp_path / "scene.xml"
    scene.write_text(f"""<scene version="3.0.0">
        <emitter type="tspenvmap"><string name="filename" value="{folder}/f_%04d.exr"/>
        <string name="cache_dir" value="{planted}"/></emitter>
        <sensor type="perspective"><film type="hdrfilm"><integer name="width" value="4"/>
        <integer name="height" value="4"/></film></sensor><shape type="sphere"/></scene>""")
    with pytest.warns(UserWarning, match="ignoring the scene's cache_dir"):
        mi.load_file(str(scene))
    assert not marker.exists()
    assert sorted(p.name for p in planted.iterdir()) == ["state.pkl"]  # neither read nor written
    assert any((tmp_path / "mine").rglob("*.npz"))  # the process's own store was used


def test_planted_pickle_does_not_run_through_sample_seq(tmp_path):
    marker = tmp_path / "ran"
    store = LightStore(tmp_path / "store")
    seq = mi_tspenv.load_sequence("flame", (32, 16), n_frames=4)
    keys = SequenceKeys(seq, config_key("tsp", {}, 0))
    for t in range(4):
        _plant(store.checkpoint_path(keys.key(t)), marker)
    _plant(tmp_path / "out" / "state.pkl", marker)  # where sample_seq kept its state before
    args = ["--sequence", "flame", "--n-frames", "4", "--env-res", "32x16", "--figures", "0",
            "--quiet", "--cache-dir", str(store.root), "--out", str(tmp_path / "out")]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert sample_seq.main(args) == 0
    assert not marker.exists()
    assert all(store.get(keys.key(t)) is not None for t in range(4))


# -- content keys ------------------------------------------------------------------------------


def _lights(seq, store: LightStore, method: str = "tsp", **kw) -> SequenceLights:
    return SequenceLights(seq, method, {}, 0, store, **kw)


def test_in_place_rewrite_with_same_size_and_time_misses(tmp_path):
    folder = _frames(tmp_path, n=5)
    pattern = str(folder / "f_%04d.exr")
    store = LightStore(tmp_path / "store")
    first = _lights(mi_tspenv.load_sequence(pattern), store)
    before = [first[t].lights for t in range(5)]
    # rewrite frames 2-4 with other pixels, then restore size and time exactly (cp -p, rsync -a)
    other = _frames(tmp_path, n=5, seed=9, name="other")
    for t in (2, 3, 4):
        dst, src = folder / f"f_{t:04d}.exr", other / f"f_{t:04d}.exr"
        st = dst.stat()
        data = src.read_bytes()
        assert len(data) == st.st_size and data != dst.read_bytes()
        dst.write_bytes(data)
        os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))
    seq = mi_tspenv.load_sequence(pattern)
    second = _lights(seq, store)
    got = [second[t] for t in range(2)]
    assert second.computed == 0, "frames 0 and 1 did not change: read from the store"
    got += [second[t] for t in range(2, 5)]
    assert second.computed == 5, "frames 2-4 changed: computed again (from frame 0 on)"
    ref = mi_tspenv.sample_sequence(seq, "tsp")
    for t in range(5):
        np.testing.assert_array_equal(got[t].lights.power, ref[t].lights.power)
    for t in (0, 1):
        np.testing.assert_array_equal(got[t].lights.power, before[t].power)
    # the rewritten frames' lights are not the stored ones (their counts may be equal)
    assert all(not np.array_equal(got[t].lights.power, before[t].power) for t in (2, 3, 4))


def test_identical_copy_elsewhere_hits(tmp_path):
    folder = _frames(tmp_path, n=4)
    copy = tmp_path / "elsewhere" / "copy"
    copy.mkdir(parents=True)
    for p in folder.iterdir():
        (copy / ("g" + p.name[1:])).write_bytes(p.read_bytes())  # other names, same bytes
    store = LightStore(tmp_path / "store")
    a = _lights(mi_tspenv.load_sequence(str(folder)), store)
    ra = [a[t] for t in range(4)]
    b = _lights(mi_tspenv.load_sequence(str(copy)), store)
    rb = [b[t] for t in range(4)]
    assert a.computed == 4 and b.computed == 0
    for x, y in zip(ra, rb, strict=True):
        np.testing.assert_array_equal(x.lights.ids, y.lights.ids)


def test_generator_arguments_get_their_own_entries(tmp_path):
    store = LightStore(tmp_path / "store")
    dim = mi_tspenv.load_sequence("flame", (32, 16), n_frames=2)
    bright = mi_tspenv.load_sequence("flame", (32, 16), n_frames=2, brightness=3.0)
    a, b = _lights(dim, store), _lights(bright, store)
    pa, pb = a[1].lights.total_power(), b[1].lights.total_power()
    assert b.computed == 2 and not np.allclose(pa, pb)


def test_key_covers_every_module_method_and_library():
    names = {p.as_posix().split("mi_tspenv/")[-1] for p in code_files()}
    for module in ("sequence.py", "kcenter.py", "lights.py", "sphere.py", "methods.py",
                   "generators/flame.py", "tsp/sampler.py", "baselines/sts.py", "state.py"):
        assert module in names, module
    assert any("kernel" in n for n in names)
    assert not any(n.startswith(("render/", "report/", "studies/", "cli/")) for n in names)
    base = config_key("tsp", {}, 0)
    assert base != config_key("tsp", {"n_superpixels": 200}, 0)
    assert base != config_key("tsp", {}, 40) != config_key("sis", {}, 40)
    from mi_tspenv import store as store_mod

    versions = store_mod.library_versions()
    assert {"numpy", "scipy", "numba", "opencv-contrib-python-headless", "python"} <= set(versions)


def test_a_change_of_any_hashed_byte_changes_the_key(tmp_path, monkeypatch):
    from mi_tspenv import store as store_mod

    pkg = tmp_path / "mi_tspenv"
    pkg.mkdir()
    copy = pkg / "kcenter.py"
    copy.write_bytes((ROOT / "mi_tspenv" / "kcenter.py").read_bytes())
    monkeypatch.setattr(store_mod, "code_files", lambda: [copy])
    monkeypatch.setattr(store_mod, "__file__", str(pkg / "store.py"))
    keys = []
    for edit in (b"", b"# a comment\n"):
        copy.write_bytes(copy.read_bytes() + edit)
        store_mod.code_digest.cache_clear()
        keys.append(config_key("tsp", {}, 0))
    store_mod.code_digest.cache_clear()
    assert keys[0] != keys[1]


# -- damage, checkpoints, size -----------------------------------------------------------------


def test_corrupt_entry_is_warned_recomputed_and_rewritten(tmp_path):
    seq = mi_tspenv.load_sequence("flame", (32, 16), n_frames=3)
    store = LightStore(tmp_path / "store")
    a = _lights(seq, store)
    ref = a[2]
    path = store.entry_path(a.key(2))
    path.write_bytes(b"garbage")
    b = _lights(seq, store)
    with pytest.warns(UserWarning, match="damaged entry"):
        again = b[2]
    np.testing.assert_array_equal(again.lights.power, ref.lights.power)
    assert store.get(a.key(2)) is not None  # rewritten
    c = _lights(seq, store)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        c[2]
    assert c.computed == 0


def test_checkpoints_every_k_frames_and_at_close(tmp_path, monkeypatch):
    seq = mi_tspenv.load_sequence("flame", (32, 16), n_frames=10)
    store = LightStore(tmp_path / "store")
    saved = []
    real = state_mod.save_state

    def counting(path, sampler, meta=None):
        saved.append(Path(path).name)
        return real(path, sampler, meta)

    monkeypatch.setattr(state_mod, "save_state", counting)
    a = _lights(seq, store, checkpoint_every=4)
    a[9]
    assert len(saved) == 2  # after frames 3 and 7, not after every frame
    a.close()
    assert len(saved) == 3 and list((store.root / "states").iterdir()) == [
        store.checkpoint_path(a.key(9))]  # older checkpoints are dropped



def test_a_longer_sequence_goes_on_from_the_checkpoint(tmp_path):
    folder = _frames(tmp_path, n=6)
    store = LightStore(tmp_path / "store")
    a = _lights(mi_tspenv.load_sequence(str(folder)), store, checkpoint_every=100)
    a[5]
    a.close()  # the checkpoint after frame 5
    _frames(tmp_path, n=2, seed=5, first=6)  # two more frames arrive
    longer = mi_tspenv.load_sequence(str(folder))
    b = _lights(longer, store)
    got = b[7]
    assert len(longer) == 8 and b.computed == 2  # frames 6 and 7 only
    ref = mi_tspenv.sample_sequence(longer, "tsp")[7]
    np.testing.assert_array_equal(got.lights.ids, ref.lights.ids)


def test_resume_from_checkpoint_equals_a_full_run(tmp_path):
    seq = mi_tspenv.load_sequence("room", (32, 16), n_frames=8)
    store = LightStore(tmp_path / "store")
    a = _lights(seq, store, checkpoint_every=3)
    a[4]
    a.close()  # checkpoint after frame 4
    for t in range(8):
        store.entry_path(a.key(t)).unlink(missing_ok=True)
    b = _lights(seq, store)
    got = b[7]
    assert b.computed == 3  # frames 5, 6, 7
    ref = mi_tspenv.sample_sequence(seq, "tsp")[7]
    np.testing.assert_array_equal(got.lights.ids, ref.lights.ids)
    np.testing.assert_array_equal(got.lights.power, ref.lights.power)


def test_prune_keeps_the_bound_and_clear_empties(tmp_path):
    seq = mi_tspenv.load_sequence("flame", (32, 16), n_frames=6)
    store = LightStore(tmp_path / "store")
    a = _lights(seq, store)
    for t in range(6):
        a[t]
        os.utime(store.entry_path(a.key(t)), ns=(10**9 * (t + 1),) * 2)
    a.close()
    size = store.size_bytes()
    assert size > 0
    assert store.prune(size - 1) == 1 and store.size_bytes() <= size - 1
    assert not store.has(a.key(0)) and store.has(a.key(1)) and store.has(a.key(5))
    assert store.has_checkpoint(a.key(5))  # the oldest go first
    store.clear()
    assert store.size_bytes() == 0 and store.root.is_dir()


def test_cache_command(tmp_path, capsys):
    from mi_tspenv.cli import cache

    seq = mi_tspenv.load_sequence("flame", (32, 16), n_frames=2)
    store = LightStore(tmp_path / "store")
    _lights(seq, store)[1]
    assert cache.main(["info", "--cache-dir", str(store.root)]) == 0
    assert "2 light sets" in capsys.readouterr().out
    assert cache.main(["clear", "--cache-dir", str(store.root)]) == 0
    assert store.size_bytes() == 0
    assert cache.main(["clear", "--cache-dir", str(tmp_path / "a_file")]) == 0
    (tmp_path / "f").write_text("x")
    assert cache.main(["clear", "--cache-dir", str(tmp_path / "f")]) == 2


def test_a_step_interrupted_midway_is_never_checkpointed(tmp_path, monkeypatch):
    """Ctrl-C inside a sampler step leaves a half-updated sampler: close() must not save it."""
    seq = mi_tspenv.load_sequence("flame", (32, 16), n_frames=4)
    store = LightStore(tmp_path / "store")
    step = mi_tspenv.OnlineSampler.step
    calls = {"n": 0}

    def dying(self, frame, n_lights=None):
        calls["n"] += 1
        if calls["n"] == 3:
            self._impl.superpixels._next_id += 1000  # half an update ...
            raise KeyboardInterrupt  # ... then the interruption
        return step(self, frame, n_lights)

    monkeypatch.setattr(mi_tspenv.OnlineSampler, "step", dying)
    a = _lights(seq, store)
    with pytest.raises(KeyboardInterrupt):
        a[3]
    a.close()
    assert not (store.root / "states").exists() or not any((store.root / "states").iterdir())
    monkeypatch.setattr(mi_tspenv.OnlineSampler, "step", step)
    got = a[3]  # starts over: the same result as an uninterrupted run
    ref = mi_tspenv.sample_sequence(seq, "tsp")[3]
    np.testing.assert_array_equal(got.lights.ids, ref.lights.ids)
