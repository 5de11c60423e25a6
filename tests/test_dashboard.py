"""The dashboard: built from a study's results, self-contained, and shown by a real browser
(headless Chromium) without console errors, its screenshot showing the charts."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

#: Colours the screenshot must contain (tsp's red, envmap's cyan: chart marks and lines).
CHART_RGB = ((0xD6, 0x27, 0x28), (0x17, 0xBE, 0xCF))


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    """A quick study's results folder."""
    from mi_tspenv.studies.experiment import QUICK, run_study

    root = tmp_path_factory.mktemp("dash")
    run_study(QUICK, root / "study", root / "results", command="test")
    return root / "results"


def test_build_self_contained(results, tmp_path, capsys):
    from mi_tspenv.cli.dashboard import main

    out = tmp_path / "dash.html"
    assert main(["--results", str(results), "--out", str(out)]) == 0
    html = out.read_text()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    # nothing from the network: no http(s) or protocol-relative src/href, no script at all
    assert not re.search(r"""(?:src|href)\s*=\s*["']?\s*(?:https?:)?//""", html, re.I)
    assert "<script" not in html.lower() and "@import" not in html
    assert "url(http" not in html
    # every chart inline, every picture embedded
    assert html.count("<svg") == 14
    assert html.count('src="data:image/jpeg;base64,') == 4
    for title in ("Speed against accuracy", "Pareto front", "noise floor", "tsp (lights)",
                  "structured IS", "envmap, seed per frame", "PU21-SSIM per frame",
                  "one light per pixel"):
        assert title in html
    # the chart files of results/charts: matplotlib SVG, labels as text, the budgets on the
    # speed-accuracy points, times at the realistic film
    pareto = (results / "charts" / "flame-spheres_pareto_rmse.svg").read_text()
    assert pareto.startswith("<svg") and "<script" not in pareto
    assert ">x1</text>" in pareto and ">x2</text>" in pareto and "1280x720" in pareto
    assert ">tsp (lights)</text>" in pareto
    frames_e = (results / "charts" / "flame-spheres_frames_E.svg").read_text()
    assert ">flame-spheres: E(t) (Eq. 9) per frame (x1)</text>" in frames_e
    assert len(list((results / "charts").glob("*.svg"))) == 14
    # a video per method at x1 (the constant-budget baselines aside), H.264, named by the page
    names = sorted(p.name for p in (tmp_path / "dash_videos").iterdir())
    assert len(names) == html.count("<video ") == 9
    assert "flame-spheres_tsp-lights-x1.mp4" in names
    assert 'src="dash_videos/flame-spheres_tsp-lights-x1.mp4"' in html
    assert "Video: h264" in probe(tmp_path / "dash_videos" / names[0])
    capsys.readouterr()
    assert main(["--results", str(tmp_path / "missing"), "--out", str(out)]) == 2
    assert "summary.json" in capsys.readouterr().err


def _grey_run(path: Path, values, ms: float, info: dict) -> Path:
    """A run folder of uniform 16 x 16 frames ``values[t]`` as render_seq writes them."""
    from mi_tspenv.frameio import write_exr

    path.mkdir(parents=True)
    for t, v in enumerate(values):
        write_exr(path / f"frame_{t:04d}.exr", np.full((16, 16, 3), v, np.float32))
        (path / f"frame_{t:04d}.json").write_text(json.dumps(
            {"frame": t, "lights": 8, "sample_ms": ms, "render_ms": ms}))
    (path / "run.json").write_text(json.dumps(info))
    return path


def probe(video: Path) -> str:
    """ffmpeg's line describing the video stream of a file."""
    import imageio_ffmpeg

    proc = subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-hide_banner", "-i", str(video)],
                          capture_output=True, text=True, timeout=60)
    return next(ln for ln in proc.stderr.splitlines() if "Video:" in ln)


def check_video(video: Path, values, ref: float) -> None:
    """A side-by-side video of uniform 16 x 16 frames ``values[t]`` against a uniform
    reference ``ref``: H.264 yuv420p, 3 frames of 584 x 214 (panels enlarged 12 times under a
    22-row title strip), each panel the colour it should have."""
    import imageio_ffmpeg

    from mi_tspenv.render.outputs import tonemap
    from mi_tspenv.report.videos import DIFF_FULL, difference_colours

    stream = probe(video)
    assert "Video: h264" in stream and "yuv420p" in stream and "584x214" in stream, stream
    gen = imageio_ffmpeg.read_frames(str(video))
    meta = gen.__next__()
    assert meta["codec"] == "h264" and tuple(meta["size"]) == (584, 214)
    frames = [np.frombuffer(f, np.uint8).reshape(214, 584, 3).astype(int) for f in gen]
    assert len(frames) == len(values)
    grey = np.ones((1, 1, 3), np.float32)
    for img, v in zip(frames, values, strict=True):
        want = [tonemap(v * grey)[0, 0], tonemap(ref * grey)[0, 0],
                difference_colours(v * grey, ref * grey, DIFF_FULL * ref)[0, 0]]
        for i, colour in enumerate(want):
            x = i * (192 + 4) + 96
            got = img[22 + 96, x]
            assert np.abs(got - colour.astype(int)).max() <= 12, (v, i, got, colour)


def test_dashboard_of_evaluate_output(tmp_path, capsys):
    """A user's own runs (any folder names) get a page from evaluate's summary, not a
    KeyError: one line per run in each per-frame chart, a point per run, the table."""
    from mi_tspenv.cli.dashboard import main
    from mi_tspenv.cli.evaluate import main as evaluate

    ref = _grey_run(tmp_path / "ref", [0.5] * 3, 50.0, {"method": "envmap", "spp": 64})
    mine = _grey_run(tmp_path / "my<run", [0.55, 0.7, 0.55], 1.0, {"method": "tsp"})
    other = _grey_run(tmp_path / "other", [0.6, 0.62, 0.6], 4.0, {"method": "sis"})
    ref2 = _grey_run(tmp_path / "ref2", [0.51] * 3, 50.0, {"method": "envmap"})
    ev = tmp_path / "ev"
    assert evaluate(["--runs", str(mine), str(other), "--reference", str(ref), "--reference2",
                     str(ref2), "--out", str(ev)]) == 0
    out = tmp_path / "page" / "dash.html"
    assert main(["--results", str(ev), "--out", str(out)]) == 0
    html = out.read_text()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    assert "<script" not in html.lower()
    assert html.count("<svg") == 7  # 4 per-frame charts, 3 speed-accuracy charts
    assert "my&lt;run" in html and "my<run" not in html and "reference2" in html
    # the charts name each run in their legend: the 4 per-frame ones and the RMSE and E(t)
    # speed-accuracy ones (uniform frames: PU-SSIM 1, an error of 0 has no place on a log
    # axis); the speed-accuracy points are labelled with the runs' light counts
    for name in ("my&lt;run", "other"):
        assert html.count(f">{name}</text>") == 6, name
    assert html.count(">8 lights</text>") == 2 * 2
    # each chart's ids are its own (c<i>-...), so no chart draws another's markers or clips
    ids = re.findall(r'\bid="([^"]+)"', html)
    assert len(ids) == len(set(ids)) and all(i.startswith("c") for i in ids)
    # the table: one row per run and the floor; "my<run" (fastest) is on every front,
    # "other" (slower, worse RMSE, steadier) on the E(t) front only
    assert html.count("<tr") == 1 + 2 + 1
    pareto = json.loads((ev / "summary.json").read_text())["pareto"]
    assert pareto == {"rmse": ["my<run"], "pu_ssim": ["my<run"], "E": ["my<run", "other"]}
    assert "my&lt;run *" in html and "other *" in html
    assert not list(out.parent.glob(".dash.html.*"))
    # a video per run, H.264 that the page names by a relative path: run | reference | diff
    for name, value in (("my_run", 0.55), ("other", 0.6)):
        video = out.parent / "dash_videos" / f"{name}.mp4"
        assert f'src="dash_videos/{name}.mp4"' in html
        check_video(video, [value, 0.7 if name == "my_run" else 0.62, value], 0.5)
    assert sorted(p.name for p in (out.parent / "dash_videos").iterdir()) == [
        "my_run.mp4", "other.mp4"]
    assert html.count("<video ") == 2
    # not a summary of either kind: one line, status 2
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "summary.json").write_text("{}")
    (tmp_path / "bad" / "frames.csv").write_text("run,frame\n")
    capsys.readouterr()
    assert main(["--results", str(tmp_path / "bad"), "--out", str(tmp_path / "b.html")]) == 2
    err = capsys.readouterr().err
    assert "summary.json" in err and "Traceback" not in err
    assert not (tmp_path / "b.html").exists()


def _chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome", "chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def test_browser_loads_it(results, tmp_path):
    browser = _chromium()
    if browser is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("chromium is not installed (CI must install it: see .ci/run)")
        pytest.skip("chromium not found (apt-get install chromium); runs in CI")
    page = results / "dashboard.html"
    shot = tmp_path / "shot.png"
    profile = tempfile.mkdtemp(prefix="chromium-profile-")
    try:
        proc = subprocess.run(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={profile}", "--enable-logging=stderr", "--v=0",
             f"--screenshot={shot}", "--window-size=1400,2000", page.resolve().as_uri()],
            capture_output=True, text=True, timeout=180)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    log = proc.stdout + proc.stderr
    assert proc.returncode == 0, log[-2000:]
    # the page has no script, so the console must stay silent
    console = [ln for ln in log.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]
    assert not console, "\n".join(console)
    import cv2

    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[0] >= 1000 and img.shape[1] >= 1000
    rgb = img[..., ::-1].astype(np.int32)
    assert rgb.std() > 20  # not a blank page
    for colour in CHART_RGB:
        near = (np.abs(rgb - np.array(colour)).sum(axis=2) < 40).sum()
        assert near > 30, f"screenshot shows no chart pixels of colour {colour}"


#: Reports, in the DOM, whether the page's first video loaded (a page of the test's own, in
#: the dashboard's folder: the dashboard itself has no script).
PLAYER = """<!DOCTYPE html><html><body><video id="v" src="SRC" muted preload="auto"></video>
<pre id="out">pending</pre><script>
const v = document.getElementById("v"), o = document.getElementById("out");
v.addEventListener("loadeddata", () => {
  o.textContent = "loaded " + v.videoWidth + "x" + v.videoHeight + " " + v.duration; });
v.addEventListener("error", () => { o.textContent = "error " + (v.error && v.error.code); });
</script></body></html>"""


def test_browser_plays_the_dashboard_videos(tmp_path):
    """Chromium decodes the video the dashboard names (H.264 in a <video>), and shows the
    page with it. Runs wherever the chromium binary is (CI installs it: see .ci/run)."""
    from mi_tspenv.cli.dashboard import main
    from mi_tspenv.cli.evaluate import main as evaluate

    browser = _chromium()
    if browser is None:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail("chromium is not installed (CI must install it: see .ci/run)")
        pytest.skip("chromium not found (apt-get install chromium); runs in CI")
    ref = _grey_run(tmp_path / "ref", [0.5] * 4, 50.0, {"method": "envmap"})
    run = _grey_run(tmp_path / "tsp", [0.55, 0.7, 0.55, 0.6], 1.0, {"method": "tsp"})
    assert evaluate(["--runs", str(run), "--reference", str(ref), "--out",
                     str(tmp_path / "ev")]) == 0
    page = tmp_path / "page" / "dash.html"
    assert main(["--results", str(tmp_path / "ev"), "--out", str(page)]) == 0
    src = re.search(r'<video [^>]*src="([^"]+)"', page.read_text()).group(1)
    assert src == "dash_videos/tsp.mp4"
    player = page.parent / "player.html"
    player.write_text(PLAYER.replace("SRC", src))
    log = _run_chromium(browser, ["--allow-file-access-from-files",
                                  "--virtual-time-budget=8000", "--dump-dom",
                                  player.resolve().as_uri()])
    m = re.search(r'<pre id="out">([^<]*)</pre>', log)
    assert m and m.group(1).startswith("loaded 584x214 "), log[-2000:]
    assert float(m.group(1).split()[-1]) == pytest.approx(4 / 12, abs=0.05)  # 4 frames, 12 fps
    shot = tmp_path / "shot.png"
    _run_chromium(browser, [f"--screenshot={shot}", "--window-size=1200,1400",
                            page.resolve().as_uri()])
    import cv2

    img = cv2.imread(str(shot), cv2.IMREAD_COLOR)
    assert img is not None and img.shape[:2] == (1400, 1200)
    assert img.astype(np.int32).std() > 20  # charts drawn, not a blank page


def _run_chromium(browser: str, args: list[str]) -> str:
    """Run headless Chromium with a fresh profile; its stdout and stderr."""
    profile = tempfile.mkdtemp(prefix="chromium-profile-")
    try:
        proc = subprocess.run(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
             "--no-first-run", "--disable-background-networking", "--disable-component-update",
             "--disable-sync", f"--user-data-dir={profile}", *args],
            capture_output=True, text=True, timeout=180)
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-2000:]
    return proc.stdout + proc.stderr


def test_a_study_page_shows_the_coherence_studies_beside_it(results, tmp_path):
    """With the coherence and flicker studies' files in the results folder (as in the
    project's results/), the study's page gets the coherence section: the targets, the
    sources of tsp's flicker before the remedies and after, and both studies' per-frame E(t)
    charts, inlined without clashing ids."""
    from mi_tspenv.cli.coherence_study import main as coherence
    from mi_tspenv.cli.dashboard import main
    from mi_tspenv.cli.flicker import main as flicker

    folder = tmp_path / "results"
    shutil.copytree(results, folder)
    assert coherence(["--frames", "2", "--env-res", "32x16", "--res", "8x8", "--ref-spp", "4",
                      "--cases", "flame-grace_flame", "--data", str(tmp_path), "--out",
                      str(folder), "--quiet"]) == 0
    assert flicker(["--cases", "flame", "--runs", "tsp,tsp-before,tsp-paper,q2tree",
                    "--env-res", "32x16", "--out", str(folder), "--quiet"]) == 0
    out = tmp_path / "dash.html"
    assert main(["--results", str(folder), "--out", str(out)]) == 0
    html = out.read_text()
    assert '<a href="#coherence">coherence</a>' in html and '<h2 id="coherence">' in html
    summary = json.loads((folder / "coherence.json").read_text())
    met = [t for t in summary["targets"] if t["met"] is not None]
    assert f"Met: {sum(t['met'] for t in met)} of {len(met)}." in html
    section = html[html.index('<h2 id="coherence">'):]
    for ref in ("envmap", "pixels"):
        assert f"<td class='l'>flame-grace_flame</td><td class='l'>{ref}</td>" in section
    # the breakdown: the probe's three tsp runs, their E(t) the flicker study's means
    rows = [r.split(",") for r in (folder / "flicker.csv").read_text().splitlines()]
    cols = rows[0]
    for run, name in (("tsp-before", "tsp before the remedies"), ("tsp", "tsp"),
                      ("tsp-paper", "tsp (paper)")):
        e = np.mean([float(r[cols.index("E")]) for r in rows[1:] if r[1] == run])
        assert f"<td class='l'>flame</td><td class='l'>{name}</td><td>{e:.4g}</td>" in section
    assert "<td class='l'>flame</td><td class='l'>q2tree" not in section  # tsp's runs only
    # 14 study charts, 2 of the coherence study, 1 of the flicker study; every id once
    assert html.count("<svg") == 14 + 2 + 1
    assert "flame-grace_flame: E(t) against pixels" in section
    assert "flame: E(t) per frame (probe)" in section
    ids = re.findall(r'\bid="([^"]+)"', html)
    assert len(ids) == len(set(ids))
    # a real browser parses it: every chart an element of the page, the console silent
    browser = _chromium()
    if browser is not None or os.environ.get("CI", "").lower() == "true":
        assert browser is not None, "chromium is not installed (CI must install it)"
        log = _run_chromium(browser, ["--enable-logging=stderr", "--v=0", "--dump-dom",
                                      out.resolve().as_uri()])
        assert not [ln for ln in log.splitlines() if ":CONSOLE" in ln or "Uncaught" in ln]
        dom = log[log.index("<html"):]
        assert dom.count("<svg") == 14 + 2 + 1 and '<h2 id="coherence">' in dom
    # a results folder without the two studies: no section (the study's page as before)
    assert main(["--results", str(results), "--out", str(tmp_path / "plain.html")]) == 0
    assert 'id="coherence"' not in (tmp_path / "plain.html").read_text()
