"""Stress sequences (issue 7): every method on every hostile sequence, and tsp's re-seeding.

Every method must: never crash; never give a NaN or an infinite value; conserve energy (the
lights' powers sum to the frame's integral); give no light for a black frame; clean NaN,
infinite and negative pixels and report how many; keep within a light cap. After a scene cut
or a fast turn the flow cannot follow, ``tsp`` must detect it (``stats["reseeded"]``) exactly
there, and keep its ids again right after.
"""

from __future__ import annotations

import numpy as np
import pytest

import mi_tspenv
from mi_tspenv.generators import GENERATORS
from mi_tspenv.generators.stress import is_black_frame, is_nan_frame
from mi_tspenv.sequence import clean_frame
from mi_tspenv.sphere import LUMINANCE, frame_power

STRESS = ("sun", "switch", "pan_fast", "cut", "black", "constant", "broken", "tiny")
METHODS = ("tsp", "mediancut", "sis", "hsw", "q2tree", "sts")
RES = (32, 16)
N = 8


@pytest.fixture(scope="module")
def sequences():
    return {name: mi_tspenv.load_sequence(name, resolution=RES, n_frames=N) for name in STRESS}


@pytest.fixture(scope="module")
def tsp_results(sequences):
    return {name: mi_tspenv.sample_sequence(seq, "tsp") for name, seq in sequences.items()}


def _budgets(tsp_res):
    return [max(1, len(r.lights)) for r in tsp_res]


def test_all_stress_sequences_are_registered():
    for name in STRESS:
        assert name in GENERATORS


def test_tiny_is_always_8x4():
    for res in (None, (64, 32), (256, 128)):
        seq = mi_tspenv.load_sequence("tiny", resolution=res, n_frames=3)
        assert seq[0].shape == (4, 8, 3)


def test_broken_frames_hold_nan_inf_and_negatives(sequences):
    seq = sequences["broken"]
    frames = [seq.raw(i) for i in range(N)]
    assert all(np.isnan(f).all() == is_nan_frame(i) for i, f in enumerate(frames))
    f0 = frames[0]
    assert np.isnan(f0).any() and np.isposinf(f0).any() and np.isneginf(f0).any()
    assert (f0[np.isfinite(f0)] < 0).any()


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("name", STRESS)
def test_method_survives_stress(sequences, tsp_results, name, method):
    seq = sequences[name]
    results = (tsp_results[name] if method == "tsp"
               else mi_tspenv.sample_sequence(seq, method, n_lights=_budgets(tsp_results[name])))
    assert len(results) == N
    for i, res in enumerate(results):
        raw = seq.raw(i)
        frame, n_bad = clean_frame(raw)
        ls = res.lights
        for a in (ls.directions, ls.power, ls.solid_angle):
            assert np.isfinite(a).all(), f"{name} frame {i}: non-finite light data"
        assert (ls.power >= 0).all() and (ls.solid_angle >= 0).all()
        assert res.stats["bad_pixels"] == n_bad
        assert len(np.unique(ls.ids)) == len(ls)
        if len(ls):
            np.testing.assert_allclose(np.linalg.norm(ls.directions, axis=1), 1.0, atol=1e-9)
        total = frame_power(frame)
        if not total.max() > 0:
            assert len(ls) == 0, f"{name} frame {i}: a black frame gave {len(ls)} lights"
            continue
        if method == "hsw":  # Monte Carlo estimator: exact in luminance only (documented)
            np.testing.assert_allclose(ls.total_power() @ LUMINANCE, total @ LUMINANCE,
                                       rtol=1e-6)
        else:
            np.testing.assert_allclose(ls.total_power(), total, rtol=1e-6,
                                       atol=1e-12 * total.max())
        if res.labels is not None:
            assert res.labels.shape == frame.shape[:2]
            assert res.labels.min() == 0 and res.labels.max() == len(ls) - 1


def test_black_frames_give_no_light_through_the_default_budgets(sequences):
    """Methods that follow tsp's light count get a valid budget on black frames."""
    seq = sequences["black"]
    for method in ("mediancut", "sis", "hsw", "q2tree", "sts"):
        results = mi_tspenv.sample_sequence(seq, method)
        for i, res in enumerate(results):
            assert (len(res.lights) == 0) == is_black_frame(i), (method, i)


@pytest.mark.parametrize("method", METHODS)
def test_light_cap_holds(sequences, method):
    for name in ("sun", "switch", "broken", "tiny"):
        results = mi_tspenv.sample_sequence(sequences[name], method, n_lights=7)
        assert all(len(r.lights) <= 7 for r in results), name


def test_bad_pixels_are_counted(sequences):
    seq = sequences["broken"]
    sampler = mi_tspenv.OnlineSampler("tsp")
    for i in range(N):
        raw = seq.raw(i)
        expected = int((~np.isfinite(raw) | (raw < 0)).any(axis=-1).sum())
        res = sampler.step(raw)
        assert res.stats["bad_pixels"] == expected > 0
        if is_nan_frame(i):
            assert expected == raw.shape[0] * raw.shape[1] and len(res.lights) == 0


# -- tsp: cut and failed-flow detection ---------------------------------------------------------


def _ids_kept(results, t):
    prev, cur = results[t - 1].lights.ids, results[t].lights.ids
    return float(np.isin(cur, prev).mean())


@pytest.mark.parametrize("name", ["cut", "pan_fast"])
def test_tsp_reseeds_exactly_at_the_cut_and_is_coherent_again(name):
    n = 10
    seq = mi_tspenv.load_sequence(name, resolution=(64, 32), n_frames=n)
    results = mi_tspenv.sample_sequence(seq, "tsp")
    k = n // 2
    reseeded = [t for t, r in enumerate(results) if r.stats["reseeded"]]
    assert reseeded == [k]
    assert results[k].stats["flow_residual"] > 0.2
    assert _ids_kept(results, k) == 0.0  # all new ids after a re-seed
    for t in (k + 1, k + 2):
        assert _ids_kept(results, t) >= 0.8, f"{name} frame {t}"
    # Ids are never reused after the re-seed.
    before = np.concatenate([r.lights.ids for r in results[:k]])
    assert not np.isin(results[k].lights.ids, before).any()


def test_tsp_reseed_threshold_is_a_parameter():
    seq = mi_tspenv.load_sequence("cut", resolution=(64, 32), n_frames=6)
    results = mi_tspenv.sample_sequence(seq, "tsp", reseed_threshold=2.0)
    assert not any(r.stats["reseeded"] for r in results)


@pytest.mark.parametrize("name, n_frames", [("flame", 120), ("room", 120), ("sunsky", 120),
                                            ("sunsky", 12)])
def test_no_false_cut_on_normal_sequences(name, n_frames):
    """The measure tsp re-seeds on stays under its threshold on every frame pair."""
    from mi_tspenv.tsp.flow import backward_flow, flow_residual
    from mi_tspenv.tsp.superpixels import SuperpixelParams

    threshold = SuperpixelParams().reseed_threshold
    seq = mi_tspenv.load_sequence(name, resolution=(64, 32), n_frames=n_frames)
    prev = seq[0]
    worst = 0.0
    for t in range(1, n_frames):
        cur = seq[t]
        worst = max(worst, flow_residual(prev, cur, backward_flow(prev, cur)))
        prev = cur
    assert worst < 0.75 * threshold, f"{name}: residual {worst:.3f}"


def test_stability_study_writes_its_tables(tmp_path):
    """The study (scripts/stability.py) on a small subset, renders included."""
    from mi_tspenv.cli.stability import main

    argv = ["--frames", "3", "--env-res", "32x16", "--res", "16x16", "--envmap-spp", "2",
            "--sequences", "black,tiny", "--methods", "tsp,hsw,envmap", "--out",
            str(tmp_path), "--quiet"]
    assert main(argv) == 0
    import csv

    rows = list(csv.DictReader(open(tmp_path / "stability.csv")))
    assert [(r["sequence"], r["method"]) for r in rows] == [
        (s, m) for s in ("black", "tiny") for m in ("tsp", "hsw", "envmap")]
    for r in rows:
        assert r["crash"] == "" and r["render_error"] == ""
        assert float(r["rmse"]) >= 0 and float(r["et"]) >= 0
        assert r["black_render_ok"] == "True"
    md = (tmp_path / "stability.md").read_text()
    assert "| tsp |" in md and "## Failures" in md
    assert main(["--sequences", "nope", "--out", str(tmp_path)]) == 2


def test_the_sequence_cleans_its_frames_once(sequences):
    """``seq[i]`` is the cleaned frame (every consumer gets the same, none cleans again);
    ``raw(i)`` keeps NaN, infinities and negatives; the count is the sequence's and reaches
    the samplers' stats."""
    seq = sequences["broken"]
    tsp = mi_tspenv.sample_sequence(seq, "tsp")
    sts = mi_tspenv.sample_sequence(seq, "sts", n_lights=4)
    for i in range(N):
        frame, n_bad = clean_frame(seq.raw(i))
        assert np.array_equal(seq[i], frame) and np.isfinite(seq[i]).all()
        assert (seq[i] >= 0).all() and not seq[i].flags.writeable
        assert seq.bad_pixels(i) == n_bad > 0
        assert tsp[i].stats["bad_pixels"] == sts[i].stats["bad_pixels"] == n_bad
    clean = sequences["sun"]
    assert clean[0] is clean[0] and clean.bad_pixels(0) == 0
    assert np.array_equal(clean[0], clean.raw(0))
