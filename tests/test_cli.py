"""The command line (issue 15): names listed in --help and checked by argparse, the valid keys
of --params named, frame ranges A:B:S, --overwrite, logging with -v/-q, the program's name
under ``mi-tspenv COMMAND``; bad input one line, exit 2."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mi_tspenv.cli import args as A
from mi_tspenv.cli import dashboard, evaluate, render_seq, sample_seq

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--scene", str(ROOT / "scenes" / "spheres.xml"), "--sequence", "flame", "--n-frames",
        "8", "--env-res", "32x16", "--res", "16x12", "--spp", "1"]


def _render(tmp_path: Path, *extra: str, out: str = "out") -> int:
    return render_seq.main([*TINY, "--out", str(tmp_path / out), "--cache-dir",
                            str(tmp_path / "cache"), *extra])


def _one_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def test_help_lists_every_name(capsys):
    from mi_tspenv.methods import method_names
    from mi_tspenv.render.emitter import MODES
    from mi_tspenv.render.loop import INTEGRATORS
    from mi_tspenv.render.outputs import TONEMAPS

    with pytest.raises(SystemExit) as e:
        render_seq.main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    for names in (method_names(), MODES, INTEGRATORS, TONEMAPS):
        assert "{" + ",".join(names) + "}" in text, names
    for flag in ("--overwrite", "-v, --verbose", "-q, --quiet", "A:B[:S]"):
        assert flag in text
    with pytest.raises(SystemExit):
        sample_seq.main(["--help"])
    from mi_tspenv.methods import names

    assert "{" + ",".join(names(("online", "offline"))) + "}" in capsys.readouterr().out


def test_program_name_under_mi_tspenv(capsys):
    from mi_tspenv.__main__ import main

    with pytest.raises(SystemExit):
        main(["render", "--help"])
    assert capsys.readouterr().out.startswith("usage: mi-tspenv render ")
    assert main(["render", "--method", "nope"]) == 2
    assert _one_line(capsys).startswith("mi-tspenv render: error: --method: unknown 'nope' "
                                        "(choose from ")
    assert main(["sample", "--sequence", "flame", "--frames", "x"]) == 2
    assert _one_line(capsys).startswith("mi-tspenv sample: error: --frames: ")
    # run directly, its own name again
    assert render_seq.main(["--method", "nope"]) == 2
    assert _one_line(capsys).startswith("render_seq: error: --method: unknown 'nope'")


@pytest.mark.parametrize("text, want", [
    ("3", (3, 4, 1)), ("2:10", (2, 10, 1)), ("2:10:3", (2, 10, 3)), (":5", (0, 5, 1)),
    ("4:", (4, None, 1)), ("::2", (0, None, 2)), ("1:9:", (1, 9, 1)),
])
def test_frame_ranges(text, want):
    assert A.parse_frames(text) == want


@pytest.mark.parametrize("text", ["a:b", "1:2:3:4", "0:5:0", "0:5:-1", "5:2", "-1:3", "1:x:2",
                                  ""])
def test_bad_frame_ranges(text):
    with pytest.raises(A.UsageError, match="--frames"):
        A.parse_frames(text)


@pytest.mark.parametrize("argv, needle", [
    (["--mode", "both"], "--mode: unknown 'both' (choose from lights, strata)"),
    (["--integrator", "bidir"], "--integrator: unknown 'bidir' (choose from manylights"),
    (["--tonemap", "aces"], "--tonemap: unknown 'aces' (choose from reinhard, clip)"),
    (["--spp", "0"], "--spp: must be >= 1, got 0"),
    (["--spp", "many"], "--spp: expected a positive integer, got 'many'"),
    (["--res", "16by12"], "--res: expected WxH"),
    (["--env-res", "32x32"], "--env-res: "),
    (["--exposure", "bright"], "--exposure: expected a number, got 'bright'"),
    (["--max-depth", "2.5"], "--max-depth: expected an integer, got '2.5'"),
    (["--frames", "0:4:0"], "--frames: the step of '0:4:0' must be >= 1"),
    (["--light-extent", "disc"], "light_extent: unknown 'disc' (choose from point, texel)"),
    (["--light-extent", "texel", "--integrator", "path"],
     "light_extent: only the manylights integrator renders a light set with it (this run "
     "uses path)"),
    (["--params", "bogus=1"], "(valid: a, alpha, b, beta, "),
    (["--method", "sis", "--params", "bogus=1"], "sis: unknown parameter(s) bogus (valid: a, "
                                                 "b, direction, n_layers)"),
])
def test_bad_input_is_one_line_exit_2(tmp_path, capsys, argv, needle):
    assert _render(tmp_path, *argv) == 2
    line = _one_line(capsys)
    assert needle in line, line
    assert not (tmp_path / "out").exists()


def test_frame_step_renders_every_sth_frame(tmp_path, capsys):
    assert _render(tmp_path, "--frames", "1:7:2", "-q") == 0
    out = tmp_path / "out"
    assert sorted(p.name for p in out.glob("frame_*.json")) == [
        "frame_0001.json", "frame_0003.json", "frame_0005.json"]
    assert "3 frames rendered" in capsys.readouterr().out
    # a rerun with another step adds the missing frames, keeps the done ones
    assert _render(tmp_path, "--frames", "1:7", "-q") == 0
    assert "3 frames rendered, 3 already complete" in capsys.readouterr().out


def test_light_extent_reaches_manylights_and_the_run_record(tmp_path, capsys):
    from mi_tspenv.frameio import read_frame

    args = ("--frames", "2:3", "--integrator", "manylights", "-q")
    assert _render(tmp_path, *args, out="point") == 0
    assert _render(tmp_path, *args, "--light-extent", "texel", out="texel") == 0
    run = json.loads((tmp_path / "texel" / "run.json").read_text())
    assert run["integrator_props"] == {"light_extent": "texel"}
    assert "integrator_props" not in json.loads((tmp_path / "point" / "run.json").read_text())
    # tsp's lights sit between pixel centres: texel lights shine from other directions
    point, texel = (read_frame(tmp_path / d / "frame_0002.exr") for d in ("point", "texel"))
    assert point.shape == texel.shape and not (point == texel).all()


def test_overwrite_replaces_only_with_the_flag(tmp_path, capsys):
    assert _render(tmp_path, "--frames", "0:2", "-q") == 0
    out = tmp_path / "out"
    (out / "notes.txt").write_text("mine")
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    capsys.readouterr()
    assert _render(tmp_path, "--frames", "0:1", "--spp", "2", "-q") == 2
    line = _one_line(capsys)
    assert "spp" in line and "--overwrite" in line
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps  # untouched
    assert _render(tmp_path, "--frames", "0:1", "--spp", "2", "--overwrite", "-q") == 0
    assert json.loads((out / "run.json").read_text())["spp"] == 2
    # the earlier run's frames are gone (frame 1 was not rendered again); other files stay
    assert sorted(p.name for p in out.iterdir()) == [
        "frame_0000.exr", "frame_0000.json", "frame_0000.png", "notes.txt", "run.json"]
    assert (out / "notes.txt").read_text() == "mine"
    # bad input with --overwrite removes nothing
    capsys.readouterr()
    assert _render(tmp_path, "--frames", "0:99", "--overwrite", "-q") == 2
    assert "frames" in _one_line(capsys) and (out / "frame_0000.exr").is_file()


def test_logging_default_quiet_verbose(tmp_path, capsys):
    assert _render(tmp_path, "--frames", "0:1", out="a") == 0
    err = capsys.readouterr().err
    assert "1/1 frames" in err and "configuration:" not in err  # progress shown by default
    assert _render(tmp_path, "--frames", "0:1", "-q", out="b") == 0
    assert capsys.readouterr().err == ""
    assert _render(tmp_path, "--frames", "0:1", "-v", out="c") == 0
    err = capsys.readouterr().err
    assert "render_seq: configuration: RenderConfig(" in err and "1/1 frames" in err


def test_sample_frame_step_and_overwrite(tmp_path, capsys):
    base = ["--sequence", "flame", "--n-frames", "8", "--env-res", "32x16", "--cache-dir",
            str(tmp_path / "store"), "--figures", "0", "-q"]
    out = tmp_path / "rep"
    assert sample_seq.main([*base, "--frames", "0:8:3", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("frame_*.json")) == [
        "frame_0000.json", "frame_0003.json", "frame_0006.json"]
    assert json.loads((out / "frame_0003.json").read_text())["ids_kept"] is not None
    capsys.readouterr()
    assert sample_seq.main([*base, "--n-lights", "4", "--out", str(out)]) == 2
    assert "--overwrite" in _one_line(capsys)
    assert sample_seq.main([*base, "--n-lights", "4", "--frames", "0:2", "--overwrite",
                            "--out", str(out)]) == 0
    assert sorted(p.name for p in out.glob("frame_*.json")) == [
        "frame_0000.json", "frame_0001.json"]
    capsys.readouterr()
    assert sample_seq.main([*base, "--params", "bogus=1"]) == 2
    assert "(valid: a, alpha," in _one_line(capsys)


def test_evaluate_and_dashboard_never_replace_without_overwrite(tmp_path, capsys):
    assert _render(tmp_path, "--frames", "0:2", "-q", out="run") == 0
    assert _render(tmp_path, "--frames", "0:2", "-q", "--spp", "4", out="ref") == 0
    ev = ["--runs", str(tmp_path / "run"), "--reference", str(tmp_path / "ref"), "--out",
          str(tmp_path / "ev"), "-q"]
    assert evaluate.main(ev) == 0
    summary = (tmp_path / "ev" / "summary.json").read_bytes()
    capsys.readouterr()
    assert evaluate.main(ev) == 2
    assert "--overwrite" in _one_line(capsys)
    assert evaluate.main([*ev, "--overwrite"]) == 0
    assert json.loads((tmp_path / "ev" / "summary.json").read_bytes()) == json.loads(summary)
    page = tmp_path / "ev" / "dash.html"
    db = ["--results", str(tmp_path / "ev"), "--out", str(page)]
    assert dashboard.main(db) == 0
    page.write_text("earlier")
    capsys.readouterr()
    assert dashboard.main(db) == 2
    assert "--overwrite" in _one_line(capsys) and page.read_text() == "earlier"
    assert dashboard.main([*db, "--overwrite"]) == 0
    assert page.read_text().startswith("<!DOCTYPE html>")
