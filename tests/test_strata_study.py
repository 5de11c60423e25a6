"""The strata study (``mi_tspenv.studies.strata_study``) on a tiny configuration."""

from __future__ import annotations

import json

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
