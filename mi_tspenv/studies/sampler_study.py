"""The sampler's own figures: strata counts, id persistence, balance and speed of ``tsp``.

For each sequence it runs ``tsp`` in the modes of :func:`modes`: with split parts tracked (this
project's default), ``untracked`` (``track_splits=False``: parts renewed every frame, Eq. 8
still tested per superpixel) and as the paper has it (``paper``: no tracked parts, Eq. 8 on the
whole mapped set, the literal split mean, the plain k-center;
:func:`mi_tspenv.studies.coherence_study.paper_params`), and reports

- the number of strata per frame (the algorithm's own count, as the paper reports 260 and 97);
- the fraction of lights whose id was already there on the previous frame (plain and
  power-weighted): how much of the light set is *the same lights*, frame to frame;
- the balance of importance: the coefficient of variation of ``Gamma = L dw^(1/4)`` over the
  strata, against that of a lat-long grid with as many cells on the same frame;
- the merged regions mapped from the previous frame (Section 3.3), median over frames, out of
  the median number the previous frame had;
- milliseconds per frame (median, per stage).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from ..methods import OnlineSampler
from ..sequence import load_sequence
from ..sphere import luminance, pixel_solid_angles

#: Where the shared real maps live, relative to a checkout.
DATA = Path(__file__).resolve().parents[3] / "shared" / "data"


def grid_cv(frame: np.ndarray, n_cells: int, a: float = 1.0, b: float = 0.25) -> float:
    """Coefficient of variation of the importance over a lat-long grid of about ``n_cells``."""
    h, w = frame.shape[:2]
    rows = max(1, int(round(np.sqrt(n_cells / 2))))
    cols = max(1, int(round(n_cells / rows)))
    grid = (np.arange(h) * rows // h)[:, None] * cols + (np.arange(w) * cols // w)[None, :]
    sa = pixel_solid_angles(h)
    lum = np.bincount(grid.ravel(), (luminance(frame) * sa).ravel())
    gamma = lum**a * np.bincount(grid.ravel(), sa.ravel()) ** b
    return float(gamma.std() / gamma.mean()) if gamma.mean() > 0 else 0.0


def modes() -> dict[str, dict]:
    """The study's ``tsp`` modes: name -> parameters."""
    from .coherence_study import paper_params

    return {"tracked": {}, "untracked": {"track_splits": False}, "paper": paper_params()}


def run_sequence(seq, **params) -> dict:
    """Run ``tsp`` over a sequence and gather its figures."""
    sampler = OnlineSampler("tsp", **params)
    counts, kept, kept_w, cv, cv_grid, ms = [], [], [], [], [], []
    mapped, groups = [], []
    stages: dict[str, list[float]] = {}
    prev = None
    for t in range(len(seq)):
        frame = seq[t]
        n_groups = sampler._impl.state.group_ids.size  # merged regions the frame can map
        tic = time.perf_counter()
        res = sampler.step(frame)
        ms.append((time.perf_counter() - tic) * 1e3)
        if t > 0 and "mapped" in res.stats:
            mapped.append(res.stats["mapped"])
            groups.append(n_groups)
        for k, v in res.timings_ms.items():
            stages.setdefault(k, []).append(v)
        n = len(res.lights)
        counts.append(n)
        if n == 0:
            prev = None
            continue
        y = luminance(res.lights.power)
        gamma = y * res.lights.solid_angle**0.25
        cv.append(float(gamma.std() / gamma.mean()) if gamma.mean() > 0 else 0.0)
        cv_grid.append(grid_cv(frame, n))
        if prev is not None:
            same = np.isin(res.lights.ids, prev)
            kept.append(float(same.mean()))
            kept_w.append(float((y * same).sum() / max(y.sum(), 1e-300)))
        prev = res.lights.ids
    return {
        "frames": len(seq),
        "resolution": list(seq[0].shape[1::-1]),
        "lights_median": float(np.median(counts)),
        "lights_min": int(min(counts)),
        "lights_max": int(max(counts)),
        "ids_kept": float(np.mean(kept)) if kept else None,
        "ids_kept_power": float(np.mean(kept_w)) if kept_w else None,
        "gamma_cv": float(np.median(cv)),
        "gamma_cv_grid": float(np.median(cv_grid)),
        "mapped_median": float(np.median(mapped)) if mapped else None,
        "groups_median": float(np.median(groups)) if groups else None,
        "ms_median": float(np.median(ms[1:] if len(ms) > 1 else ms)),
        "ms_first": float(ms[0]),
        "stages_ms": {k: float(np.median(v[1:] if len(v) > 1 else v)) for k, v in stages.items()},
    }


def sequences(n_frames: int, resolution: tuple[int, int], data: Path = DATA) -> dict:
    """The study's sequences: the built-ins and the real maps of ``data`` turning (when
    present)."""
    out = {name: load_sequence(name, resolution, n_frames=n_frames)
           for name in ("flame", "room", "sunsky")}
    for name in ("museum.exr", "hall.hdr"):
        if (data / name).is_file():
            out[f"turntable:{name}"] = load_sequence(
                "turntable", resolution, n_frames=n_frames, source=str(data / name))
    return out


def study(n_frames: int = 120, resolutions=((256, 128), (512, 256)), progress=print,
          data: Path = DATA) -> dict:
    """The whole study: every sequence, every mode of :func:`modes`, each resolution (after
    the benchmark's warm-up, so that no first frame pays numba's compiling or loading of the
    kernels: :func:`~mi_tspenv.studies.bench.warm_up`)."""
    from .bench import warm_up

    warm_up(["tsp"])
    out: dict = {"n_frames": n_frames, "modes": modes(), "runs": []}
    for res in resolutions:
        for name, seq in sequences(n_frames, res, data).items():
            for mode, params in out["modes"].items():
                row = {"sequence": name, "mode": mode, **run_sequence(seq, **params)}
                out["runs"].append(row)
                progress(f"{name} {res[0]}x{res[1]} {mode}: "
                         f"{row['lights_median']:.0f} lights, kept {row['ids_kept']:.3f}, "
                         f"{row['ms_median']:.0f} ms/frame")
    return out


def markdown(result: dict, command: str) -> str:
    """The study as a Markdown table."""
    lines = [
        "# The tsp sampler: strata, persistence, balance, speed",
        "",
        f"Generated by `{command}` ({result['n_frames']} frames per sequence). "
        "`kept`: fraction of lights whose id was there on the previous frame (mean over "
        "frames); `kept (power)`: the same weighted by the lights' luminous power. "
        "`CV`: coefficient of variation of the importance over the strata (median over "
        "frames), `CV grid`: the same for a lat-long grid with as many cells. "
        "`mapped`: merged regions of the previous frame mapped again (Section 3.3), median "
        "over frames, of the median number there were. Modes: `tracked`, split parts tracked "
        "(the default); `untracked`, parts renewed every frame (`track_splits=False`) with "
        "Eq. 8 tested on each superpixel alone; `paper`, the paper read literally (parts "
        "renewed, Eq. 8 on the whole mapped set, the literal split mean, the plain k-center: "
        f"`{result.get('modes', {}).get('paper', '')}`). `ms/frame`: wall clock, median over "
        "the frames after the first; `first frame ms`: the first frame's, after a warm-up on "
        "small frames (kernels compiled and loaded; the first run on a machine compiles them: "
        "`python scripts/bench.py --cold-start`).",
        "",
        "| sequence | res | mode | lights (median, min-max) | kept | kept (power) | mapped | "
        "CV | CV grid | ms/frame | first frame ms |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in result["runs"]:
        mapped = "-" if r.get("mapped_median") is None else \
            f"{r['mapped_median']:.0f} of {r['groups_median']:.0f}"
        lines.append(
            f"| {r['sequence']} | {r['resolution'][0]}x{r['resolution'][1]} | "
            f"{r['mode']} | {r['lights_median']:.0f} "
            f"({r['lights_min']}-{r['lights_max']}) | {r['ids_kept']:.3f} | "
            f"{r['ids_kept_power']:.3f} | {mapped} | {r['gamma_cv']:.2f} | "
            f"{r['gamma_cv_grid']:.2f} | {r['ms_median']:.0f} | {r['ms_first']:.0f} |")
    return "\n".join(lines) + "\n"


def write(result: dict, out: Path, command: str) -> None:
    """Write ``sampler_study.json`` and ``SAMPLER.md`` into ``out``."""
    from ..fileio import atomic_write_bytes, write_json

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "sampler_study.json", result)
    atomic_write_bytes(out / "SAMPLER.md", markdown(result, command).encode())
