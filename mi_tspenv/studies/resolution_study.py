"""The resolution study: ``tsp``'s strata and light count for the same content at several
resolutions (issue 12).

Two kinds of "the same content":

- ``generated``: each built-in generator renders its frames at each resolution (point samples
  of the same procedural scene, so the frames differ by what each pixel grid sees);
- ``stored``: the frames rendered at the largest resolution, and their area averages at each
  smaller one (one capture stored at several resolutions).

For each, ``tsp`` runs with the working resolution (``work_rows=128``, the default), with
nearest-pixel labels instead of the boundary decision (``refine_boundaries=False``), with a
working resolution of 256 rows, and at the frames' own resolution (``work_rows=None``, the
behaviour before the working resolution). Reported per frame and resolution: the light count,
the agreement of the strata with those at 512x256 (the fraction of the sphere on which they
coincide, :func:`~mi_tspenv.tsp.resolution.strata_agreement`), the same for the temporal
superpixels the strata are made of and for the regions after the mapping and the first merge
phase (where a disagreement of the strata comes from: the superpixels, the merges, or the
splits after them), how much the frames themselves differ from those at 512x256 (both
area-averaged to the smallest resolution, :func:`content_difference`: the stored frames agree
to rounding, the generated ones by what each pixel grid sees), the relative irradiance error
of the lights against their own frame (:func:`~mi_tspenv.tsp.target.light_set_error`: whether
the strata, where they differ, light as well) and the largest relative error of the lights'
total power against the frame's integral.

Run it with ``python scripts/resolution_study.py`` (writes ``results/RESOLUTION.md`` and
``results/resolution_study.json``).
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

#: Sequences, heights (the frames are 2H x H) and the reference height of the study.
SEQUENCES = ("flame", "room", "sunsky")
HEIGHTS = (128, 256, 512, 1024)
REF_HEIGHT = 256
#: Rows of the cells the lights' irradiance error is measured against (1e-5 to 1e-4 from every
#: pixel; :func:`~mi_tspenv.tsp.target.irradiance_cells`).
IRRADIANCE_ROWS = 128
#: name -> tsp parameters of each variant.
VARIANTS = {
    "work128": {},
    "work128_nearest": {"refine_boundaries": False},
    "work256": {"work_rows": 256},
    "own": {"work_rows": None},
}


def _frames(name: str, heights, n_frames: int) -> dict[str, dict[int, list[np.ndarray]]]:
    """Frames per mode (``generated``, ``stored``) and height."""
    import cv2

    from ..sequence import load_sequence

    gen = {}
    for h in heights:
        seq = load_sequence(name, resolution=(2 * h, h), n_frames=120)
        gen[h] = [seq[t] for t in range(n_frames)]
    top = max(heights)
    stored = {h: [f if h == top else np.ascontiguousarray(
        cv2.resize(f, (2 * h, h), interpolation=cv2.INTER_AREA)) for f in gen[top]]
        for h in heights}
    return {"generated": gen, "stored": stored}


def content_difference(frame: np.ndarray, ref: np.ndarray, rows: int) -> tuple[float, float]:
    """How much two frames of the same content differ, at a common resolution.

    Parameters
    ----------
    frame, ref
        ``(H, 2H, 3)`` linear RGB frames, any heights of at least ``rows``.
    rows
        Height both are area-averaged to (``cv2.INTER_AREA``) before they are compared.

    Returns
    -------
    l1 : float
        Solid-angle weighted relative L1 difference of the luminance,
        ``sum(w |L - L_ref|) / sum(w L_ref)``.
    share : float
        Fraction of the sphere's solid angle where the luminances differ by more than 1 % of
        ``L_ref``.
    """
    import cv2

    from ..sphere import luminance, pixel_solid_angles

    lum = [luminance(np.ascontiguousarray(cv2.resize(f, (2 * rows, rows),
                                                     interpolation=cv2.INTER_AREA)))
           for f in (frame, ref)]
    w = pixel_solid_angles(rows)
    diff = np.abs(lum[0] - lum[1])
    l1 = float(np.sum(w * diff) / max(float(np.sum(w * lum[1])), 1e-300))
    share = float(np.sum(w[diff > 0.01 * lum[1]]) / np.sum(w))
    return l1, share


def _run(frames: list[np.ndarray], params: dict) -> dict:
    from ..methods import OnlineSampler
    from ..sphere import frame_power
    from ..tsp.target import light_set_error

    sampler = OnlineSampler("tsp", **params)
    labels, sp_labels, merged, counts, ms, irr, err = [], [], [], [], [], [], 0.0
    for f in frames:
        t0 = time.perf_counter()
        res = sampler.step(f)
        ms.append((time.perf_counter() - t0) * 1e3)
        labels.append(res.labels)
        sp_labels.append(sampler._impl.last_superpixels.labels)
        merged.append(sampler._impl.last_strata.merged_regions)
        counts.append(len(res.lights))
        irr.append(light_set_error(f, res.lights, rows=IRRADIANCE_ROWS))
        total = frame_power(f)
        err = max(err, float(np.max(np.abs(res.lights.total_power() - total)
                                    / np.maximum(total, 1e-300))))
    return {"labels": labels, "sp_labels": sp_labels, "merged": merged, "counts": counts,
            "ms": ms, "irradiance_error": irr, "power_error": err}


def study(sequences=SEQUENCES, heights=HEIGHTS, n_frames: int = 10, variants=None,
          progress=print) -> dict:
    """Run the study; returns rows of ``sequence, mode, variant, height`` with ``counts``,
    ``content_l1`` and ``content_share`` (per frame, :func:`content_difference` against the
    frame at :data:`REF_HEIGHT` of the same mode),
    ``agreement``, ``merged_agreement`` and ``sp_agreement`` (per frame, of the strata, of the
    regions after the mapping and the first merge phase and of the superpixels with those at
    :data:`REF_HEIGHT` of the same mode and variant), ``irradiance_error`` (per
    frame), ``power_error`` and ``ms_median``."""
    from ..tsp.resolution import strata_agreement

    variants = variants or VARIANTS
    heights = tuple(sorted(heights))
    ref_h = REF_HEIGHT if REF_HEIGHT in heights else heights[len(heights) // 2]
    rows = []
    for name in sequences:
        frames = _frames(name, heights, n_frames)
        for mode, per_height in frames.items():
            content = {h: [content_difference(f, r, heights[0]) for f, r in
                           zip(per_height[h], per_height[ref_h], strict=True)]
                       for h in heights}
            for var, params in variants.items():
                runs = {h: _run(per_height[h], params) for h in heights}
                for h in heights:
                    agree, merged_agree, sp_agree = (
                        [strata_agreement(a, b) for a, b in
                         zip(runs[h][key], runs[ref_h][key], strict=True)]
                        for key in ("labels", "merged", "sp_labels"))
                    rows.append({"sequence": name, "mode": mode, "variant": var,
                                 "params": params, "resolution": [2 * h, h],
                                 "counts": runs[h]["counts"], "agreement": agree,
                                 "content_l1": [c[0] for c in content[h]],
                                 "content_share": [c[1] for c in content[h]],
                                 "merged_agreement": merged_agree, "sp_agreement": sp_agree,
                                 "irradiance_error": runs[h]["irradiance_error"],
                                 "power_error": runs[h]["power_error"],
                                 "ms_median": float(np.median(runs[h]["ms"][1:] or
                                                              runs[h]["ms"]))})
                progress(f"{name} {mode} {var}: " + ", ".join(
                    f"{2 * h}x{h} {np.median(runs[h]['counts']):.0f}" for h in heights))
    return {"n_frames": n_frames, "heights": list(heights), "ref_height": ref_h, "rows": rows}


def markdown(result: dict, command: str) -> str:
    """The study as Markdown tables."""
    ref = result["ref_height"]
    lines = [
        "# Resolution independence: the same content at several resolutions (issue 12)",
        "",
        f"Generated by `{command}` ({result['n_frames']} frames per sequence; see "
        "`mi_tspenv/studies/resolution_study.py`). `generated`: each generator renders at "
        "each resolution; `stored`: the frames of the largest resolution and their area "
        "averages. Variants: `work128` the default (sampled at 256x128, boundaries decided "
        "again at the input resolution), `work128_nearest` without that decision, `work256` "
        "sampled at 512x256, `own` at the frames' own resolution (before the working "
        f"resolution). `count`: median (min-max) over the frames; `vs {2 * ref}x{ref}`: the "
        "median over the frames of the count's relative difference from the count at "
        f"{2 * ref}x{ref}, and the mean agreement of the strata with those at {2 * ref}x{ref} "
        "(fraction of the sphere where they coincide); `superpixels agree`: the same for the "
        "temporal superpixels the strata are made of, `merged agree` for the regions after the "
        "mapping of the previous frame's merged groups and the first merge phase (superpixels "
        "agreeing more than the merged regions: the merges decided differently on them; the "
        "merged regions more than the strata: the splits after them); `irradiance`: the "
        "median over the frames of the lights' relative irradiance error against their own "
        f"frame (256 normals, the frame gathered into cells of {IRRADIANCE_ROWS} rows; "
        "`mi_tspenv.tsp.target.light_set_error`); `power`: the largest "
        "relative error of the lights' total power; `ms/frame`: wall clock of this run "
        "(median over the frames after the first; on a shared machine: `results/BENCH.md` "
        "measures speed).",
        "",
        f"| sequence | mode | variant | resolution | count | count vs {2 * ref}x{ref} | "
        f"strata agree | merged agree | superpixels agree | content | irradiance | power | "
        "ms/frame |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    refs = {(r["sequence"], r["mode"], r["variant"]): r for r in result["rows"]
            if r["resolution"][1] == ref}
    for r in result["rows"]:
        base = refs[(r["sequence"], r["mode"], r["variant"])]
        diff = np.median([abs(a - b) / max(b, 1) for a, b in
                          zip(r["counts"], base["counts"], strict=True)])
        c = r["counts"]
        lines.append(
            f"| {r['sequence']} | {r['mode']} | {r['variant']} | "
            f"{r['resolution'][0]}x{r['resolution'][1]} | {np.median(c):.0f} "
            f"({min(c)}-{max(c)}) | {100 * diff:.1f} % | {np.mean(r['agreement']):.3f} | "
            f"{np.mean(r['merged_agreement']):.3f} | {np.mean(r['sp_agreement']):.3f} | "
            f"{np.mean(r['content_l1']):.4f} ({100 * np.mean(r['content_share']):.0f} %) | "
            f"{np.median(r['irradiance_error']):.5f} | "
            f"{r['power_error']:.1e} | {r['ms_median']:.0f} |")
    return "\n".join(lines) + "\n"


def write(result: dict, out: Path, command: str) -> None:
    """Write ``resolution_study.json`` and ``RESOLUTION.md`` into ``out``."""
    from ..fileio import atomic_write_bytes, write_json

    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "resolution_study.json", result)
    atomic_write_bytes(out / "RESOLUTION.md", markdown(result, command).encode())
