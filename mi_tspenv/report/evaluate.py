"""Comparing rendered runs with a reference: per-frame metrics, a summary and the Pareto front.

A *run* is a folder of ``frame_%04d.exr`` (linear) with ``frame_%04d.json`` (at least
``frame``, ``lights``, ``sample_ms``, ``render_ms``) and ``run.json``, as written by
``scripts/render_seq.py`` and by the study (:mod:`mi_tspenv.studies.experiment`). Every frame a
run shares with the reference is compared with the metrics of :mod:`mi_tspenv.metrics`: RMSE,
SSIM, PU21-PSNR, PU21-SSIM, and the temporal inconsistency ``E(t)`` of Eq. 9 between a frame and
the previous one (when both are in the run and in the reference), raw and normalised by the
reference's mean luminance (``E_norm``). Time per frame is the
sampling time plus the render time of the frame's JSON.

Outputs of :func:`evaluate_runs` (``write_outputs``): ``frames.csv`` (one row per frame per run),
``runs/<run>.csv`` (the same rows, one file per run) and ``summary.json`` (per run: means of the
metrics, medians of the times, the mean light count, the run's parameters; the reference's
noise floor when a second reference is given; the Pareto fronts).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .. import metrics
from ..sequence import read_frame

#: Per-frame image metrics: name -> (function(img, ref), True when higher is better).
IMAGE_METRICS: dict[str, tuple] = {
    "rmse": (metrics.rmse, False),
    "ssim": (metrics.ssim, True),
    "pu_psnr": (metrics.pu_psnr, True),
    "pu_ssim": (metrics.pu_ssim, True),
}
#: Every metric column, the temporal ones last (``E_norm``: E(t) normalised by the reference's
#: mean luminance, :func:`mi_tspenv.metrics.temporal_inconsistency`).
METRICS = (*IMAGE_METRICS, "E", "E_norm")
#: Error metrics of the speed-accuracy charts (lower is better after :func:`error_of`).
PARETO_METRICS = ("rmse", "pu_ssim", "E")
#: Columns of ``frames.csv``.
FRAME_COLUMNS = ("run", "frame", "lights", "sample_ms", "render_ms", "time_ms", *METRICS)


def error_of(metric: str, value: float) -> float:
    """A metric value as an error (lower is better): ``1 - x`` for SSIM-like, ``-x`` for PSNR."""
    if metric in ("ssim", "pu_ssim"):
        return 1.0 - value
    if metric == "pu_psnr":
        return -value
    return value


@dataclass
class Run:
    """A folder of rendered frames.

    Attributes
    ----------
    path
        The folder.
    name
        Its name in tables (the folder's name unless given).
    info
        ``run.json`` (empty when absent).
    frames
        Frame index -> that frame's JSON.
    """

    path: Path
    name: str
    info: dict = field(default_factory=dict)
    frames: dict[int, dict] = field(default_factory=dict)

    def image(self, t: int) -> np.ndarray:
        """Frame ``t``'s linear image, ``(H, W, 3)`` float32."""
        return read_frame(self.path / f"frame_{t:04d}.exr")


def load_run(path: str | Path, name: str | None = None) -> Run:
    """Read a run folder's ``run.json`` and frame JSONs (only frames with an EXR count).

    Raises
    ------
    FileNotFoundError
        When the folder does not exist or holds no complete frame.
    """
    path = Path(path)
    if not path.is_dir():
        raise FileNotFoundError(f"{path}: no such run folder")
    info = {}
    if (path / "run.json").is_file():
        info = json.loads((path / "run.json").read_text())
    frames: dict[int, dict] = {}
    for js in sorted(path.glob("frame_*.json")):
        exr = js.with_suffix(".exr")
        if not exr.is_file():
            continue
        try:
            data = json.loads(js.read_text())
        except ValueError:
            continue
        t = int(data.get("frame", int(js.stem.split("_")[-1])))
        frames[t] = data
    if not frames:
        raise FileNotFoundError(f"{path}: no complete frame (frame_%04d.exr with its .json)")
    return Run(path, name or path.name, info, frames)


def _ms(d: dict, key: str) -> float:
    v = d.get(key)
    return float(v) if isinstance(v, (int, float)) and v is not None else float("nan")


def compare(run: Run, reference: Run, ref_cache: dict | None = None) -> list[dict]:
    """Per-frame rows of ``run`` against ``reference`` (the frames both hold, in order).

    Parameters
    ----------
    run, reference
        Loaded runs.
    ref_cache
        Optional dict to keep the reference's images in between calls.

    Returns
    -------
    list of dict
        One row per frame, the keys of :data:`FRAME_COLUMNS` (``E`` is NaN for a frame whose
        previous frame is missing from either run).
    """
    cache = {} if ref_cache is None else ref_cache
    common = sorted(set(run.frames) & set(reference.frames))
    rows = []
    prev = None
    for t in common:
        img = run.image(t)
        if t not in cache:
            cache[t] = reference.image(t)
        ref = cache[t]
        if img.shape != ref.shape:
            raise ValueError(f"{run.path}: frame {t} is {img.shape[1]}x{img.shape[0]} but the "
                             f"reference's is {ref.shape[1]}x{ref.shape[0]}")
        js = run.frames[t]
        sample_ms, render_ms = _ms(js, "sample_ms"), _ms(js, "render_ms")
        row = {"run": run.name, "frame": t, "lights": js.get("lights"),
               "sample_ms": sample_ms, "render_ms": render_ms,
               "time_ms": sample_ms + render_ms}
        for k, (fn, _) in IMAGE_METRICS.items():
            row[k] = float(fn(img, ref))
        row["E"] = row["E_norm"] = float("nan")
        if prev is not None and prev[0] == t - 1:
            pair, ref_pair = [prev[1], img], [prev[2], ref]
            row["E"] = float(metrics.temporal_inconsistency(pair, ref_pair)[0])
            row["E_norm"] = float(metrics.temporal_inconsistency(pair, ref_pair,
                                                                 normalise=True)[0])
        prev = (t, img, ref)
        rows.append(row)
    return rows


def _finite_mean(values: Iterable[float]) -> float | None:
    a = np.asarray([v for v in values if v is not None], dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(a.mean()) if a.size else None


def _finite_median(values: Iterable[float]) -> float | None:
    a = np.asarray([v for v in values if v is not None], dtype=np.float64)
    a = a[np.isfinite(a)]
    return float(np.median(a)) if a.size else None


def summarise(rows: Sequence[dict]) -> dict:
    """One run's summary: mean of each metric (``E`` over the frames that have it), medians
    and means of the times, the mean light count and the number of frames."""
    out: dict = {"frames": len(rows)}
    for k in METRICS:
        out[k] = _finite_mean(r[k] for r in rows)
    for k in ("sample_ms", "render_ms", "time_ms"):
        out[k] = _finite_median(r[k] for r in rows)
        out[k + "_mean"] = _finite_mean(r[k] for r in rows)
    lights = [r["lights"] for r in rows if isinstance(r.get("lights"), (int, float))]
    out["lights"] = float(np.mean(lights)) if lights else None
    return out


def run_params(run: Run) -> dict:
    """The parameters that identify a run in tables (from its ``run.json``)."""
    info = run.info
    keep = ("method", "mode", "budget", "budget_mode", "seed", "integrator", "spp", "kind", "label",
            "sequence", "scene", "params", "n_lights")
    out = {k: info[k] for k in keep if k in info}
    if "scene" in out:
        out["scene"] = Path(str(out["scene"])).stem
    return out


def pareto_front(points: Sequence[tuple[float, float]]) -> list[int]:
    """Indices of the points no other point beats on both coordinates (lower is better).

    A point is on the front when no other point has a time and an error both at most its own,
    one of them strictly lower. Points with a non-finite coordinate are never on it. The
    indices are returned in order of increasing first coordinate.
    """
    idx = [i for i, (x, y) in enumerate(points) if math.isfinite(x) and math.isfinite(y)]
    idx.sort(key=lambda i: (points[i][0], points[i][1]))
    front = []
    best = math.inf
    for i in idx:
        if points[i][1] < best:
            front.append(i)
            best = points[i][1]
    return front


def fronts(runs: Sequence[dict], exclude: Iterable[str] = ()) -> dict[str, list[str]]:
    """Per metric of :data:`PARETO_METRICS`, the names of the runs on the time-error front."""
    skip = set(exclude)
    cand = [r for r in runs if r["run"] not in skip]
    out = {}
    for m in PARETO_METRICS:
        pts = [(r.get("time_ms") if r.get("time_ms") is not None else math.nan,
                error_of(m, r[m]) if r.get(m) is not None else math.nan) for r in cand]
        out[m] = [cand[i]["run"] for i in pareto_front(pts)]
    return out


def _jsonable(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.generic):
        return _jsonable(x.item())
    return x


def unique_names(paths: Sequence[Path]) -> list[str]:
    """Folder names, prefixed by their parent's name where two would be the same."""
    names = [p.name for p in paths]
    dup = {n for n in names if names.count(n) > 1}
    return [f"{p.parent.name}-{p.name}" if p.name in dup else p.name for p in paths]


def evaluate_runs(run_dirs: Sequence[str | Path], reference: str | Path,
                  reference2: str | Path | None = None, out: str | Path | None = None,
                  names: Sequence[str] | None = None) -> dict:
    """Compare runs with a reference.

    Parameters
    ----------
    run_dirs
        Run folders.
    reference
        The reference run folder.
    reference2
        Optional second reference (another seed): it is compared with the first like a run and
        reported as the noise ``floor``.
    out
        Folder for ``frames.csv``, ``runs/<run>.csv`` and ``summary.json`` (None: none written).
    names
        Names of the runs (default: the folder names, made unique).

    Returns
    -------
    dict
        ``{"reference", "floor", "runs": [...], "pareto": {...}, "rows": [...]}``; each run
        entry holds its summary (see :func:`summarise`) and parameters (:func:`run_params`).
    """
    paths = [Path(p) for p in run_dirs]
    names = list(names) if names is not None else unique_names(paths)
    ref = load_run(reference, "reference")
    cache: dict = {}
    all_rows: list[dict] = []
    entries = []
    for path, name in zip(paths, names, strict=True):
        run = load_run(path, name)
        rows = compare(run, ref, cache)
        if not rows:
            raise ValueError(f"{path}: no frame in common with the reference {ref.path}")
        all_rows.extend(rows)
        entries.append({"run": name, "dir": str(path), **run_params(run), **summarise(rows)})
    floor = None
    if reference2 is not None:
        r2 = load_run(reference2, "reference2")
        floor_rows = compare(r2, ref, cache)
        floor = {"run": "reference2", "dir": str(r2.path), **summarise(floor_rows)}
    result = {"reference": {"dir": str(ref.path), **run_params(ref),
                            "frames": len(ref.frames)},
              "floor": floor, "runs": entries, "pareto": fronts(entries), "rows": all_rows}
    if out is not None:
        write_outputs(result, out)
    return result


def write_csv(path: str | Path, rows: Sequence[dict], columns: Sequence[str]) -> None:
    """Write ``rows`` (dicts) as CSV with ``columns`` (missing keys and NaN empty, floats to 7
    significant digits)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(columns)
        for r in rows:
            w.writerow([_cell(r.get(c)) for c in columns])


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        if math.isnan(v):
            return ""
        return f"{v:.7g}" if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    return str(v)


def read_csv(path: str | Path) -> list[dict]:
    """Rows of a CSV written by :func:`write_csv`, numbers converted (empty -> NaN)."""
    out = []
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            out.append({k: _parse(v) for k, v in r.items()})
    return out


def read_json(path: str | Path, option: str = "--results"):
    """The JSON file ``path``.

    Raises
    ------
    ValueError
        One line naming ``option`` and the file when it is not JSON.
    """
    try:
        return json.loads(Path(path).read_text())
    except ValueError as e:
        raise ValueError(f"{option}: {path}: not JSON ({e})") from None


def _parse(v: str):
    if v == "":
        return float("nan")
    try:
        return int(v)
    except ValueError:
        pass
    try:
        return float(v)
    except ValueError:
        return v


def write_outputs(result: dict, out: str | Path) -> None:
    """``frames.csv``, ``runs/<run>.csv`` and ``summary.json`` of :func:`evaluate_runs`."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = result["rows"]
    write_csv(out / "frames.csv", rows, FRAME_COLUMNS)
    for e in result["runs"]:
        write_csv(out / "runs" / f"{e['run']}.csv", [r for r in rows if r["run"] == e["run"]],
                  FRAME_COLUMNS)
    summary = {k: v for k, v in result.items() if k != "rows"}
    (out / "summary.json").write_text(json.dumps(_jsonable(summary), indent=1) + "\n")
