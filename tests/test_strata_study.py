"""The strata study (``mi_tspenv.studies.strata_study``) on a tiny configuration."""

from __future__ import annotations

import json

import numpy as np
import pytest

from mi_tspenv.studies.strata_study import StrataStudyConfig, _warp, render_times, run_strata_study

TINY = StrataStudyConfig(combos=(("flame", "spheres.xml"),), n_frames=8, frames=3, film=(8, 8),
                         env_res=(16, 8), spp=2, ref_spp=16, samplers=("independent",),
                         warps=("conditional", "nested:rows:w2"), seeds=1)


@pytest.mark.usefixtures("jit")
def test_tiny_study_rows_and_files(tmp_path):
    rows = run_strata_study(TINY, tmp_path, log=lambda _: None)
    assert [r["method"] for r in rows] == ["envmap", "strata-conditional",
                                           "strata-nested:rows:w2"]
    env = rows[0]
    assert env["e_t_vs_envmap_independent"] == 1.0 and not env["target_met"]
    for r in rows:
        assert r["e_t"] > 0 and r["rmse"] > 0
        assert r["e_t_vs_envmap_independent"] == pytest.approx(r["e_t"] / env["e_t"])
    saved = json.loads((tmp_path / "strata_study.json").read_text())
    assert saved["rows"] == rows
    table = (tmp_path / "strata_study.md").read_text()
    assert "| flame | spheres.xml | strata-conditional |" in table


def test_setting_names():
    assert _warp("conditional") == {"warp": "conditional", "order": "id", "hold": 0.0, "window": 1}
    assert _warp("nested:rows:0.1") == {"warp": "nested", "order": "rows", "hold": 0.1,
                                        "window": 1}
    assert _warp("conditional:w3")["window"] == 3


@pytest.mark.usefixtures("jit")
def test_render_times_cover_every_setting():
    times = render_times(TINY, combo=("flame", "spheres.xml"), film=(8, 8), repeats=2,
                         log=lambda _: None)
    assert set(times) == {"envmap", "conditional", "nested:rows:w2"}
    assert all(t > 0 for t in times.values())


@pytest.mark.parametrize("argv, message", [(["--warps", "spiral"], "warps: 'spiral'"),
                                           (["--warps", "nested:zigzag"], "the order one of"),
                                           (["--frames", "1"], "--frames: must be at least 2")])
def test_cli_bad_input_one_line_exit_2(tmp_path, capsys, argv, message):
    from mi_tspenv.studies.strata_study import main

    assert main([*argv, "--out", str(tmp_path / "o")]) == 2
    out = capsys.readouterr().out.strip()
    assert message in out and "\n" not in out
    assert not (tmp_path / "o").exists()


@pytest.mark.usefixtures("jit")
def test_cli_timing_only_prints_and_writes_nothing(tmp_path, capsys, monkeypatch):
    import mi_tspenv.studies.strata_study as study

    monkeypatch.setattr(study, "QUICK", TINY)
    monkeypatch.setattr(study, "render_times", lambda cfg: {"envmap": 10.0, "conditional": 12.0})
    assert study.main(["--quick", "--timing-only", "--out", str(tmp_path / "o")]) == 0
    assert "conditional: 12.0 ms (1.20 x envmap)" in capsys.readouterr().out
    assert not (tmp_path / "o").exists()


def test_moved_share_zero_for_a_still_map_and_the_turn_for_a_turning_one():
    from mi_tspenv.generators import GENERATORS
    from mi_tspenv.studies.strata_study import moved_share

    still = [GENERATORS["flame"](0, 8, 16)] * 3
    assert np.all(moved_share(still) == 0)
    turning = [GENERATORS["room"](i, 8, 16, clouds=0.0, switch_frame=-1) for i in range(3)]
    shares = moved_share(turning)
    assert shares.shape == (2,) and np.all((shares > 0.005) & (shares < 0.5))


@pytest.mark.usefixtures("jit")
def test_turned_frame_zero_shows_the_later_frame_of_room():
    """The rigid bound's ``to_world`` turns frame 0 the way ``room`` turns (not the other way)."""
    from mi_tspenv.generators import GENERATORS
    from mi_tspenv.render.envtexture import lookup
    from mi_tspenv.sphere import pixel_directions
    from mi_tspenv.studies.strata_study import turn_per_frame, turned

    turn = turn_per_frame("room")
    assert turn == 0.75 and turn_per_frame("flame") is None
    frames = [GENERATORS["room"](i, 30, 64, clouds=0.0, switch_frame=-1) for i in (0, 8)]
    d = pixel_directions(64).reshape(-1, 3)
    err = {}
    for sign in (1, -1):
        rot = np.array(turned(sign * turn * 8).matrix, dtype=np.float64).reshape(4, 4)[:3, :3]
        shown = lookup(frames[0], d @ rot)  # frame 0 seen through to_world = rot
        err[sign] = np.abs(shown - lookup(frames[1], d)).mean()
    assert err[1] < 0.3 * err[-1]


@pytest.mark.usefixtures("jit")
def test_bounds_rows_on_a_turning_sequence(tmp_path):
    from mi_tspenv.studies.strata_study import run_bounds

    cfg = StrataStudyConfig(combos=(("room", "spheres.xml"),), n_frames=8, frames=3, film=(8, 8),
                            env_res=(16, 8), spp=2, ref_spp=16, seeds=1)
    rows = run_bounds(cfg, tmp_path, log=lambda _: None)
    assert [r["method"] for r in rows] == ["envmap", "strata-conditional"]
    for r in rows:
        assert r["reference_floor"] > 0 and 0 < r["moved_share"] < 1
        assert r["e_t"] > 0 and r["e_t_per_frame_seed"] > 0 and r["e_t_rigid"] > 0
        assert r["e_t_rigid_vs_envmap"] == pytest.approx(r["e_t_rigid"] / rows[0]["e_t"])
    assert rows[0]["e_t_vs_envmap"] == 1.0
    saved = json.loads((tmp_path / "strata_bounds.json").read_text())
    assert saved["rows"] == rows
    assert "| room | spheres.xml |" in (tmp_path / "strata_bounds.md").read_text()


@pytest.mark.usefixtures("jit")
def test_bounds_rows_without_a_turn():
    from mi_tspenv.studies.strata_study import run_bounds

    cfg = StrataStudyConfig(combos=(("flame", "spheres.xml"),), n_frames=8, frames=2, film=(8, 8),
                            env_res=(16, 8), spp=2, ref_spp=16, seeds=1)
    rows = run_bounds(cfg, log=lambda _: None)
    assert all(r["e_t_rigid"] is None and r["e_t_rigid_vs_envmap"] is None for r in rows)
    assert all(r["e_t_per_frame_seed"] > 0 for r in rows)
