"""Tests of mi_tspenv.sequence (reading, writing, loading sequences) and of sphere conventions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from synthetic import captured_map_file

import mi_tspenv
from mi_tspenv import sphere
from mi_tspenv.frameio import read_frame, resample, write_exr
from mi_tspenv.sequence import EnvSequence, clean_frame, load_sequence


def _ramp(h: int = 16, w: int = 32, scale: float = 1.0) -> np.ndarray:
    """A frame whose channels differ (catches RGB/BGR swaps) and that spans a real HDR range."""
    r = np.linspace(0.01, 100.0, h * w).reshape(h, w)
    img = np.stack([r, 0.5 * r[::-1], np.full((h, w), 0.25)], axis=-1) * scale
    return img.astype(np.float32)


def _write_exr_channels(path: Path, channels: dict[str, np.ndarray]) -> None:
    import OpenEXR

    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with OpenEXR.File(header, channels) as f:
        f.write(str(path))


# ---------------------------------------------------------------------------------- reading


def test_exr_round_trip(tmp_path):
    img = _ramp()
    p = tmp_path / "a.exr"
    write_exr(p, img)
    back = read_frame(p)
    assert back.dtype == np.float32 and back.shape == img.shape
    np.testing.assert_array_equal(back, img)
    # No temporary file is left beside it.
    assert sorted(x.name for x in tmp_path.iterdir()) == ["a.exr"]


def test_exr_half_round_trip(tmp_path):
    img = _ramp()
    p = tmp_path / "h.exr"
    write_exr(p, img, half=True)
    np.testing.assert_allclose(read_frame(p), img, rtol=1e-3)


def test_exr_separate_channels_and_alpha(tmp_path):
    img = _ramp()
    p = tmp_path / "sep.exr"
    _write_exr_channels(p, {"R": img[..., 0].copy(), "G": img[..., 1].copy(),
                            "B": img[..., 2].copy(), "A": np.ones(img.shape[:2], np.float32)})
    np.testing.assert_array_equal(read_frame(p), img)


def test_one_channel_exr_gets_three_channels(tmp_path):
    y = _ramp()[..., 0].copy()
    p = tmp_path / "y.exr"
    _write_exr_channels(p, {"Y": y})
    back = read_frame(p)
    assert back.shape == y.shape + (3,)
    for c in range(3):
        np.testing.assert_array_equal(back[..., c], y)


def test_hdr_reading(tmp_path):
    import cv2

    img = _ramp()
    p = tmp_path / "a.hdr"
    assert cv2.imwrite(str(p), img[..., ::-1].copy())  # OpenCV writes BGR
    back = read_frame(p)
    assert back.shape == img.shape and back.dtype == np.float32
    # RGBE: 8-bit mantissas sharing the exponent of the pixel's largest channel.
    tol = img.max(axis=-1, keepdims=True) / 128.0
    assert (np.abs(back - img) <= tol).all()
    assert back[..., 0].sum() > back[..., 1].sum() > back[..., 2].sum()  # RGB order kept


def test_missing_file_names_it(tmp_path):
    p = tmp_path / "nope.exr"
    with pytest.raises(FileNotFoundError, match="nope.exr"):
        read_frame(p)
    with pytest.raises(FileNotFoundError, match="nope.exr"):
        load_sequence(str(p))


@pytest.mark.parametrize("suffix", [".exr", ".hdr"])
def test_corrupt_file_is_value_error_naming_it(tmp_path, suffix):
    p = tmp_path / f"broken{suffix}"
    p.write_bytes(b"\x76\x2f\x31\x01 this is not an image" * 10)
    with pytest.raises(ValueError, match=f"broken\\{suffix}"):
        read_frame(p)
    seq = load_sequence(str(p))
    with pytest.raises(ValueError, match="broken"):
        seq[0]


def test_unsupported_suffix(tmp_path):
    p = tmp_path / "a.png"
    p.write_bytes(b"x")
    with pytest.raises(ValueError, match="a.png"):
        read_frame(p)


# ---------------------------------------------------------------------------------- loading


def test_single_file_sequence(tmp_path):
    img = _ramp()
    p = tmp_path / "one.exr"
    write_exr(p, img)
    seq = load_sequence(str(p))
    assert isinstance(seq, EnvSequence) and len(seq) == 1
    np.testing.assert_array_equal(seq[0], img)
    np.testing.assert_array_equal(seq[-1], img)
    with pytest.raises(IndexError):
        seq[1]
    assert not seq[0].flags.writeable
    assert len(load_sequence(p)) == 1  # a PathLike works too


def test_directory_sorted_by_name(tmp_path):
    for name, v in (("f_b.exr", 2.0), ("f_a.exr", 1.0), ("f_c.hdr", 3.0)):
        img = np.full((8, 16, 3), v, dtype=np.float32)
        if name.endswith(".hdr"):
            import cv2

            cv2.imwrite(str(tmp_path / name), img)
        else:
            write_exr(tmp_path / name, img)
    (tmp_path / "notes.txt").write_text("not a frame")
    seq = load_sequence(str(tmp_path))
    assert len(seq) == 3
    np.testing.assert_allclose([seq[i].mean() for i in range(3)], [1.0, 2.0, 3.0], rtol=0.01)
    assert [f.mean() for f in seq[0:2]] == pytest.approx([1.0, 2.0])


def test_empty_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="no .exr or .hdr"):
        load_sequence(str(tmp_path))


@pytest.mark.parametrize("first", [0, 1])
def test_printf_pattern(tmp_path, first):
    for i in range(first, first + 3):
        write_exr(tmp_path / f"f_{i:04d}.exr", np.full((8, 16, 3), float(i), np.float32))
    seq = load_sequence(str(tmp_path / "f_%04d.exr"))
    assert len(seq) == 3
    assert [float(seq[i][0, 0, 0]) for i in range(3)] == [first, first + 1, first + 2]
    # a gap in the numbering is refused, naming the missing frame (it used to stop silently)
    write_exr(tmp_path / f"f_{first + 4:04d}.exr", np.zeros((8, 16, 3), np.float32))
    with pytest.raises(ValueError, match=f"f_{first + 3:04d}.exr is missing"):
        load_sequence(str(tmp_path / "f_%04d.exr"))


def test_printf_pattern_without_frames(tmp_path):
    with pytest.raises(FileNotFoundError, match="f_%04d"):
        load_sequence(str(tmp_path / "f_%04d.exr"))


def test_resolution_resampling(tmp_path):
    img = _ramp(32, 64)
    write_exr(tmp_path / "big.exr", img)
    seq = load_sequence(str(tmp_path / "big.exr"), resolution=(32, 16))
    f = seq[0]
    assert f.shape == (16, 32, 3) and f.dtype == np.float32
    np.testing.assert_allclose(f.mean(axis=(0, 1)), img.mean(axis=(0, 1)), rtol=1e-3)
    up = load_sequence(str(tmp_path / "big.exr"), resolution=(128, 64))[0]
    assert up.shape == (64, 128, 3)
    np.testing.assert_allclose(resample(img, (64, 32)), img)  # same size: unchanged


def test_bad_resolution_argument(tmp_path):
    write_exr(tmp_path / "a.exr", _ramp())
    for bad in ((100, 30), (0, 0), "wide", (10,)):
        with pytest.raises(ValueError, match="resolution"):
            load_sequence(str(tmp_path / "a.exr"), resolution=bad)


def test_not_two_to_one_is_rejected(tmp_path):
    write_exr(tmp_path / "square.exr", np.ones((16, 16, 3), np.float32))
    seq = load_sequence(str(tmp_path / "square.exr"))
    with pytest.raises(ValueError, match="2:1"):
        seq[0]
    # ... unless it is resampled to a lat-long size.
    assert load_sequence(str(tmp_path / "square.exr"), resolution=(32, 16))[0].shape == (16, 32, 3)


def test_resolution_change_within_directory(tmp_path):
    write_exr(tmp_path / "a.exr", np.ones((8, 16, 3), np.float32))
    write_exr(tmp_path / "b.exr", np.ones((16, 32, 3), np.float32))
    seq = load_sequence(str(tmp_path))
    seq[0]
    with pytest.raises(ValueError, match="resolution"):
        seq[1]
    fixed = load_sequence(str(tmp_path), resolution=(16, 8))
    assert fixed[1].shape == (8, 16, 3)


def test_bad_specs(tmp_path):
    with pytest.raises(ValueError, match="not a built-in"):
        load_sequence("no_such_builtin")
    with pytest.raises(ValueError):
        load_sequence(42)
    write_exr(tmp_path / "a.exr", _ramp())
    with pytest.raises(ValueError, match="built-ins only"):
        load_sequence(str(tmp_path / "a.exr"), n_frames=3)
    with pytest.raises(FileNotFoundError):
        load_sequence(str(tmp_path / "missing" / "dir"))


def test_existing_sequence_passes_through(tmp_path):
    write_exr(tmp_path / "a.exr", _ramp(32, 64))
    seq = load_sequence(str(tmp_path / "a.exr"))
    assert load_sequence(seq) is seq
    assert load_sequence(seq, resolution=(32, 16))[0].shape == (16, 32, 3)


def test_clean_frame():
    f = np.ones((4, 8, 3), np.float32)
    same, n = clean_frame(f)
    assert same is f and n == 0
    f[0, 0, 1] = np.nan
    f[1, 2] = -1.0
    f[3, 3, 0] = np.inf
    out, n = clean_frame(f)
    assert n == 3 and np.isfinite(out).all() and (out >= 0).all()
    assert out[2, 2, 2] == 1.0


# --------------------------------------------------------------------------------- real maps


def test_real_museum_exr(tmp_path):
    p = captured_map_file("museum.exr", tmp_path)  # or its generated stand-in
    f = read_frame(p)
    assert f.shape == (256, 512, 3) and f.dtype == np.float32
    assert np.isfinite(f).all() and f.max() > 1.0 and f.min() >= 0.0
    seq = mi_tspenv.load_sequence(str(p), resolution=(256, 128))
    assert len(seq) == 1 and seq[0].shape == (128, 256, 3)
    np.testing.assert_allclose(sphere.frame_power(seq[0]), sphere.frame_power(f), rtol=0.05)


def test_real_hall_hdr(tmp_path):
    p = captured_map_file("hall.hdr", tmp_path)  # or its generated stand-in, an RGBE file
    f = read_frame(p)
    assert f.shape == (512, 1024, 3) and f.dtype == np.float32
    assert np.isfinite(f).all() and f.max() > 1.0 and f.min() >= 0.0
    small = mi_tspenv.load_sequence(str(p), resolution=(256, 128))[0]
    np.testing.assert_allclose(sphere.frame_power(small), sphere.frame_power(f), rtol=0.05)


# ------------------------------------------------------------------------------ conventions


@pytest.mark.parametrize("height", [1, 2, 7, 64, 257])
def test_solid_angles_sum_to_4pi(height):
    sa = sphere.pixel_solid_angles(height)
    assert sa.shape == (height, 2 * height)
    assert sa.sum() == pytest.approx(4 * np.pi, rel=1e-12)
    assert (sa > 0).all()


def test_direction_uv_inverse():
    rng = np.random.default_rng(0)
    u = rng.uniform(0.0, 1.0, 1000)
    v = rng.uniform(1e-3, 1 - 1e-3, 1000)
    d = sphere.uv_to_direction(u, v)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0)
    u2, v2 = sphere.direction_to_uv(d)
    np.testing.assert_allclose(u2, u, atol=1e-12)
    np.testing.assert_allclose(v2, v, atol=1e-12)
    # Mitsuba's envmap frame: row 0 is +y, u = 0 looks along -z, u = 1/4 along +x.
    np.testing.assert_allclose(sphere.uv_to_direction(0.0, 0.5), [0, 0, -1], atol=1e-12)
    np.testing.assert_allclose(sphere.uv_to_direction(0.25, 0.5), [1, 0, 0], atol=1e-12)
    assert sphere.pixel_directions(8)[0, 0, 1] > 0.9
    r, c = sphere.direction_to_pixel(sphere.pixel_directions(8), 8)
    np.testing.assert_array_equal(r, np.arange(8)[:, None].repeat(16, 1))
    np.testing.assert_array_equal(c, np.arange(16)[None, :].repeat(8, 0))


@pytest.mark.parametrize("height", [4, 33, 128])
def test_frame_power_of_constant_map(height):
    L = np.array([0.5, 2.0, 7.0])
    frame = np.broadcast_to(L, (height, 2 * height, 3)).astype(np.float32)
    np.testing.assert_allclose(sphere.frame_power(frame), 4 * np.pi * L, rtol=1e-6)


def test_check_frame():
    with pytest.raises(ValueError, match="2:1"):
        sphere.check_frame(np.zeros((4, 4, 3)))
    with pytest.raises(ValueError, match="RGB"):
        sphere.check_frame(np.zeros((4, 8)))
    assert sphere.check_frame(np.zeros((4, 8, 3), np.float64)).dtype == np.float32


def test_label_adjacency_wraps_seam_and_poles():
    h, w = 8, 16
    lab = np.zeros((h, w), np.int64)
    lab[3:5, 0] = 1  # touches label 2 only across the seam
    lab[3:5, w - 1] = 2
    lab[0, 2] = 3  # touches label 4 only across the north pole
    lab[0, 2 + w // 2] = 4
    lab[-1, 5] = 5  # touches label 6 only across the south pole
    lab[-1, 5 + w // 2] = 6
    pairs = {tuple(p) for p in sphere.label_adjacency(lab).tolist()}
    assert (1, 2) in pairs
    assert (3, 4) in pairs
    assert (5, 6) in pairs
    assert (1, 3) not in pairs and (2, 4) not in pairs
    for k in range(1, 7):
        assert (0, k) in pairs
    assert all(a < b for a, b in pairs)


def test_connected_components_seam_and_poles():
    h, w = 8, 16
    lab = np.zeros((h, w), np.int64)
    lab[3:6, :2] = 1  # one region split by the seam
    lab[3:6, w - 2 :] = 1
    comp, n = sphere.connected_components(lab)
    assert n == 2
    assert comp[4, 0] == comp[4, w - 1] != comp[0, 0]
    # Two polar pixels half a turn apart are connected through the pole.
    lab = np.zeros((h, w), np.int64)
    lab[0, 1] = 1
    lab[0, 1 + w // 2] = 1
    comp, n = sphere.connected_components(lab)
    assert n == 2 and comp[0, 1] == comp[0, 1 + w // 2]
    # ... but not two that are not.
    lab = np.zeros((h, w), np.int64)
    lab[2, 1] = 1
    lab[2, 1 + w // 2] = 1
    comp, n = sphere.connected_components(lab)
    assert n == 3 and comp[2, 1] != comp[2, 1 + w // 2]
