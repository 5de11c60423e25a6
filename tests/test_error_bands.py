"""Error by band of rows (the coherence study's ``--error-bands``): a run's lights kept in a band,
one light per pixel elsewhere."""

from __future__ import annotations

import json

import numpy as np
import pytest
from synthetic import disc_frame

from mi_tspenv.cli.coherence_study import main
from mi_tspenv.lights import FrameLights, LightSet, lights_from_labels
from mi_tspenv.methods import sample_sequence
from mi_tspenv.sphere import pixel_directions
from mi_tspenv.studies.error_bands import (
    band_lights,
    band_shape,
    check_bands,
    has_strata,
    in_band,
    parse_bands,
)
from mi_tspenv.studies.experiment import pixel_lights


def test_parse_bands_and_their_errors():
    assert parse_bands("0:28,28:32,32:64") == ((0, 28), (28, 32), (32, 64))
    for bad in ("3", "4:2", "2:2", "-1:3", "a:b", "0:4,", "0:4,0:4"):
        with pytest.raises(ValueError, match="--error-bands"):
            parse_bands(bad)
    check_bands(((0, 16),), 16)
    with pytest.raises(ValueError, match="--error-bands: the band 8:17 ends below the map's 16"):
        check_bands(((0, 4), (8, 17)), 16)


def test_cli_refuses_bad_bands_in_one_line(capsys):
    assert main(["--error-bands", "4:2"]) == 2
    assert main(["--error-bands", "0:65"]) == 2  # the default map has 64 rows
    err = capsys.readouterr().err
    assert "--error-bands: bands of rows a:b with 0 <= a < b, got '4:2'" in err
    assert "--error-bands: the band 0:65 ends below the map's 64 rows" in err
    assert "Traceback" not in err


@pytest.fixture(scope="module")
def frame_and_lights():
    frame = disc_frame(16, [(0.3, 0.3, 0.3, 40.0), (0.7, 0.6, 0.2, 10.0)])
    return frame, sample_sequence([frame], "tsp", n_superpixels=30)[0]


def test_a_band_of_every_row_is_the_run_itself(frame_and_lights):
    frame, fl = frame_and_lights
    out = band_lights(frame, fl, (0, 16))
    assert np.array_equal(out.lights.ids, fl.lights.ids)
    assert np.array_equal(out.lights.directions, fl.lights.directions)
    assert np.array_equal(out.lights.power, fl.lights.power)
    assert np.array_equal(out.labels, fl.labels)


def test_lights_outside_the_band_become_one_light_per_pixel(frame_and_lights):
    frame, fl = frame_and_lights
    exact = pixel_lights(frame).lights
    for band in ((0, 8), (8, 16), (5, 7)):
        keep = in_band(fl, band)
        out = band_lights(frame, fl, band)
        inside = keep[fl.labels]
        assert len(out.lights) == int(keep.sum()) + int((~inside).sum())
        # the kept lights first, as the run made them, then every other pixel's exact light
        k = int(keep.sum())
        assert np.array_equal(out.lights.ids[:k], fl.lights.ids[keep])
        assert np.array_equal(out.lights.power[:k], fl.lights.power[keep])
        assert np.array_equal(out.lights.directions[k:], exact.directions[~inside.ravel()])
        assert np.array_equal(out.lights.power[k:], exact.power[~inside.ravel()])
        assert len(np.unique(out.lights.ids)) == len(out.lights)
        np.testing.assert_allclose(out.lights.total_power(), fl.lights.total_power(),
                                   rtol=1e-12)
        # the labels index the lights: each light's power is its pixels' power
        again = lights_from_labels(frame, out.labels, out.lights.ids)
        np.testing.assert_allclose(again.power, out.lights.power, rtol=1e-12, atol=0)
    # bands that do not overlap split the run's lights
    assert int(in_band(fl, (0, 8)).sum()) + int(in_band(fl, (8, 16)).sum()) == len(fl.lights)


def test_runs_without_strata_are_told_apart(frame_and_lights):
    frame, fl = frame_and_lights
    hsw = sample_sequence([frame], "hsw", n_lights=len(fl.lights))
    assert has_strata([fl]) and not has_strata(hsw)
    with pytest.raises(ValueError, match="no strata"):
        band_lights(frame, hsw[0], (0, 8))


def test_band_shape_counts_lights_and_the_columns_their_strata_span():
    labels = np.zeros((4, 8), np.int32)  # stratum 0: columns 0-5 (an L)
    labels[:2, 4:] = 1  # columns 4-7
    labels[2:, 6:] = 2  # columns 6-7
    centres = pixel_directions(4)
    dirs = np.stack([centres[3, 0], centres[0, 5], centres[3, 7]])  # rows 3, 0, 3
    fl = FrameLights(LightSet(np.arange(3), dirs, np.ones((3, 3)), np.ones(3)), labels)
    assert in_band(fl, (2, 4)).tolist() == [True, False, True]
    assert band_shape(fl, (2, 4)) == (2, 4.0)  # 6 and 2 columns
    assert band_shape(fl, (0, 2)) == (1, 4.0)
    assert band_shape(fl, (1, 3)) == (0, 0.0)


@pytest.mark.slow
def test_a_study_with_error_bands_reports_them(tmp_path, jit):
    out = tmp_path / "res"
    assert main(["--frames", "2", "--env-res", "32x16", "--res", "8x8", "--ref-spp", "4",
                 "--cases", "sunsky-spheres", "--data", str(tmp_path), "--out", str(out),
                 "--error-bands", "0:16,0:8", "--quiet"]) == 0
    summary = json.loads((out / "coherence.json").read_text())
    rows = summary["error_bands"]
    rivals = {f"{t['rival']}-{t['rival_mode']}" for t in summary["targets"]
              if t["reference"] == "pixels" and t["metric"] in ("rmse", "E")}
    runs = ["tsp", *sorted(rivals - {"tsp"})]
    assert sorted(r["run"] for r in rows if r["band"] == "all") == sorted(runs)
    assert [r["band"] for r in rows] == [b for b in ("all", "0:16", "0:8")
                                          for _ in runs]
    own = {r["run"]: r for r in summary["rows"] if r["reference"] == "pixels"}
    by = {(r["band"], r["run"]): r for r in rows}
    for run in runs:
        assert by["all", run]["rmse"] == own[run]["rmse"]
        # a band of every row holds every light: the same light sets, the same renders
        assert by["0:16", run]["rmse"] == pytest.approx(own[run]["rmse"], rel=1e-12)
        assert by["0:16", run]["E"] == pytest.approx(own[run]["E"], rel=1e-12)
        assert by["0:16", run]["lights"] == pytest.approx(own[run]["lights"])
        # the upper half alone: fewer of the run's lights, the others exact
        assert 0 < by["0:8", run]["lights"] < by["0:16", run]["lights"]
        assert 0 < by["0:8", run]["rmse"] < float("inf")
    md = (out / "COHERENCE.md").read_text()
    assert "## Error by band of rows" in md and "| sunsky-spheres | 0:8 | tsp |" in md
