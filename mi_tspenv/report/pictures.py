"""The study's pictures: side-by-side frames of every method (the paper's Figures 4 and 6), SSIM
error maps (Figure 5) and strata (Figures 2 and 3), as PNG files (plain numpy and OpenCV)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..methods import METHODS, RENDER_KIND
from .charts import ORDER, budget_of, family

#: SSIM shown as red at or below this value, blue at 1 (the paper's Figure 5 colours).
SSIM_RED = 0.5
#: Column titles of the pictures (they are drawn at the film's own size, so they are short).
SHORT = {**{m.name: m.short for m in METHODS.values() if m.kind != RENDER_KIND},
         "tsp-strata": "tsp strata", "envmap-fixed": "envmap s=0", "envmap-frame": "envmap s=t"}


def ssim_colours(smap: np.ndarray, low: float = SSIM_RED) -> np.ndarray:
    """An SSIM map as RGB uint8: blue for 1 (equal), through green and yellow, red for ``low``."""
    import cv2

    x = np.clip((1.0 - np.asarray(smap, dtype=np.float64)) / (1.0 - low), 0.0, 1.0)
    bgr = cv2.applyColorMap(np.round(x * 255).astype(np.uint8), cv2.COLORMAP_JET)
    return bgr[..., ::-1].copy()


def _text(img: np.ndarray, text: str, x: int, y: int, scale: float = 0.38) -> None:
    import cv2

    cv2.putText(img, text, (x, y), cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)


def enlarge(img: np.ndarray, width: int) -> np.ndarray:
    """Nearest-neighbour enlargement by an integer factor to at least ``width`` pixels wide."""
    k = max(1, -(-int(width) // img.shape[1]))
    return np.repeat(np.repeat(img, k, axis=0), k, axis=1)


def grid(tiles: Sequence[Sequence[np.ndarray]], col_titles: Sequence[str],
         row_titles: Sequence[str], gap: int = 4, head: int = 18, side: int = 64) -> np.ndarray:
    """Tiles (RGB uint8, one size per column) on a white page with column and row titles."""
    rows = len(tiles)
    cols = max(len(r) for r in tiles)
    hs = [max(t.shape[0] for t in r) for r in tiles]
    ws = [max(tiles[r][c].shape[1] for r in range(rows) if c < len(tiles[r]))
          for c in range(cols)]
    width = side + sum(ws) + gap * (cols + 1)
    height = head + sum(hs) + gap * (rows + 1)
    page = np.full((height, width, 3), 255, np.uint8)
    x = side + gap
    for c in range(cols):
        title = col_titles[c] if c < len(col_titles) else ""
        for i, line in enumerate(_wrap(title, max(6, ws[c] // 7))[:2]):
            _text(page, line, x, 8 + 9 * i + (0 if len(_wrap(title, ws[c] // 7)) > 1 else 4),
                  0.32)
        x += ws[c] + gap
    y = head + gap
    for r in range(rows):
        _text(page, row_titles[r] if r < len(row_titles) else "", 4, y + hs[r] // 2 + 4)
        x = side + gap
        for c in range(cols):
            if c < len(tiles[r]):
                t = tiles[r][c]
                page[y:y + t.shape[0], x:x + t.shape[1]] = t
            x += ws[c] + gap
        y += hs[r] + gap
    return page


def _wrap(text: str, n: int) -> list[str]:
    words, lines, cur = text.split(), [], ""
    for w in words:
        if cur and len(cur) + 1 + len(w) > n:
            lines.append(cur)
            cur = w
        else:
            cur = f"{cur} {w}".strip()
    if cur:
        lines.append(cur)
    return lines or [""]


def _read_png(path: Path) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise FileNotFoundError(f"{path}: cannot read")
    return img[..., ::-1].copy()


def _runs_at(entry: dict, budget: float = 1.0) -> list[dict]:
    """The runs at ``budget`` in the paper's protocol (baselines at tsp's per-frame count)."""
    runs = [r for r in entry["runs"] if budget_of(r["run"]) == budget
            and not family(r).endswith("-const")]
    return sorted(runs, key=lambda r: ORDER.index(family(r)) if family(r) in ORDER else 99)


def side_by_side(entry: dict, root: Path, frames_shown: Sequence[int], width: int = 1
                 ) -> np.ndarray:
    """Rows: frames; columns: the reference and every run at budget 1 (tone-mapped PNGs)."""
    runs = _runs_at(entry)
    extra = ["pixels"] if (root / "pixels" / f"frame_{frames_shown[0]:04d}.png").is_file() \
        else []
    cols = ["reference"] + ["1 light/pixel" for _ in extra] + \
        [SHORT.get(family(r), r["run"]) for r in runs]
    tiles = []
    for t in frames_shown:
        row = [enlarge(_read_png(root / d / f"frame_{t:04d}.png"), width)
               for d in ["reference", *extra]]
        row += [enlarge(_read_png(Path(r["dir"]) / f"frame_{t:04d}.png"), width) for r in runs]
        tiles.append(row)
    return grid(tiles, cols, [f"frame {t}" for t in frames_shown])


def ssim_maps(entry: dict, root: Path, frames_shown: Sequence[int], width: int = 1
              ) -> np.ndarray:
    """SSIM maps against the reference of every run at budget 1 (blue: equal, red: SSIM 0.5)."""
    from ..metrics import ssim_map
    from ..sequence import read_frame

    runs = _runs_at(entry)
    tiles = []
    for t in frames_shown:
        ref = read_frame(root / "reference" / f"frame_{t:04d}.exr")
        row = []
        for r in runs:
            img = read_frame(Path(r["dir"]) / f"frame_{t:04d}.exr")
            row.append(enlarge(ssim_colours(ssim_map(img, ref)), width))
        tiles.append(row)
    return grid(tiles, [SHORT.get(family(r), r["run"]) for r in runs],
                [f"frame {t}" for t in frames_shown])


def strata_pictures(frames: Sequence[np.ndarray], sampled: dict, frames_shown: Sequence[int],
                    width: int = 128) -> np.ndarray | None:
    """Figures 2 and 3 for ``tsp``: per frame shown, its superpixels, the strata after the merge,
    the last frame's strata, those mapped onto this frame, and the final strata."""
    from .figures import region_picture

    base = sampled.get("tsp-x1")
    if base is None:
        return None
    tiles, rows = [], []
    for t in frames_shown:
        pic = base.pictures.get(t) or {}
        strata, sp = pic.get("strata"), pic.get("superpixels")
        res = base.results[t]
        if strata is None or res.labels is None:
            continue
        row = []
        row.append(region_picture(frames[t], sp.labels, sp.ids) if sp is not None
                   else np.full_like(region_picture(frames[t], res.labels, res.lights.ids), 255))
        row.append(region_picture(frames[t], strata.merged_labels,
                                  np.arange(int(strata.merged_labels.max()) + 1) + 7919 * t))
        if t > 0 and base.results[t - 1].labels is not None:
            prev = base.results[t - 1]
            row.append(region_picture(frames[t - 1], prev.labels, prev.lights.ids))
        else:
            row.append(np.full_like(row[0], 255))
        row.append(region_picture(frames[t], strata.mapped_labels,
                                  np.arange(int(strata.mapped_labels.max()) + 1)))
        row.append(region_picture(frames[t], res.labels, res.lights.ids))
        tiles.append([enlarge(x, width) for x in row])
        rows.append(f"frame {t}")
    if not tiles:
        return None
    cols = ["superpixels (Fig. 1)", "after merge (Fig. 2)", "previous frame (Fig. 3a)",
            "mapped (Fig. 3b)", "merge-split (Fig. 2, 3c)"]
    return grid(tiles, cols, rows, side=56)


def method_strata(frames: Sequence[np.ndarray], sampled: dict, t: int, width: int = 128
                  ) -> np.ndarray | None:
    """The strata of every light-set method at budget 1 (baselines at tsp's per-frame count) on
    frame ``t`` (lights as dots)."""
    from ..render.emitter import nearest_labels
    from ..sphere import direction_to_uv
    from .figures import region_picture

    tiles, cols = [], []
    for s in sampled.values():
        if s.budget != 1.0 or s.mode != "frame":
            continue
        res = s.results[t]
        labels = res.labels
        if labels is None or labels.shape != frames[t].shape[:2]:
            labels = nearest_labels(res.lights.directions, frames[t].shape[0])
        pic = enlarge(region_picture(frames[t], labels, res.lights.ids), width)
        h, w = pic.shape[:2]
        u, v = direction_to_uv(res.lights.directions)
        for uu, vv in zip(np.atleast_1d(u), np.atleast_1d(v), strict=True):
            x, y = int(uu * w) % w, min(int(vv * h), h - 1)
            pic[y, x] = (255, 255, 255)
        tiles.append(pic)
        cols.append(f"{SHORT.get(s.method, s.method)}: {len(res.lights)} lights")
    if not tiles:
        return None
    per_row = 6
    rows = [tiles[i:i + per_row] for i in range(0, len(tiles), per_row)]
    titles = [cols[i:i + per_row] for i in range(0, len(cols), per_row)]
    parts = [grid([r], ttl, [f"frame {t}"] if i == 0 else [""], side=56)
             for i, (r, ttl) in enumerate(zip(rows, titles, strict=True))]
    w = max(p.shape[1] for p in parts)
    parts = [np.pad(p, ((0, 0), (0, w - p.shape[1]), (0, 0)), constant_values=255)
             for p in parts]
    return np.concatenate(parts, axis=0)


#: JPEG quality of the pictures (they are embedded in the dashboard: small matters).
JPEG_QUALITY = 70


def write_jpeg(path: Path, rgb8: np.ndarray, quality: int = JPEG_QUALITY) -> None:
    """Write an RGB uint8 picture as JPEG, atomically."""
    import cv2

    from ..render.outputs import atomic_write_bytes

    ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(rgb8[..., ::-1]),
                           [cv2.IMWRITE_JPEG_QUALITY, int(quality)])
    if not ok:
        raise OSError(f"{path}: JPEG encoding failed")
    atomic_write_bytes(path, buf.tobytes())


def combo_figures(entry: dict, root: Path, frames: Sequence[np.ndarray], sampled: dict, cfg,
                  out_dir: Path) -> list[str]:
    """Write the pictures of one scene of a study (and of its sequence, once); their file
    names, relative to the results folder.

    Per scene: ``<scene>_frames.jpg`` and ``<scene>_ssim.jpg``; per sequence (the strata do not
    depend on the scene): ``<sequence>_strata.jpg`` and ``<sequence>_method_strata.jpg``.
    """
    shown = [t for t in cfg.figure_frames if 0 <= t < len(frames)] or [len(frames) // 2]
    from ..sequence import spec_name

    combo, seq = entry["combo"], spec_name(entry["sequence"])
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    figs = {
        f"{combo}_frames": lambda: side_by_side(entry, root, shown),
        f"{combo}_ssim": lambda: ssim_maps(entry, root, shown),
        f"{seq}_strata": lambda: strata_pictures(frames, sampled, shown),
        f"{seq}_method_strata": lambda: method_strata(frames, sampled, shown[0]),
    }
    for name, make in figs.items():
        img = make()
        if img is None:
            continue
        write_jpeg(out_dir / f"{name}.jpg", img)
        written.append(f"{out_dir.name}/{name}.jpg")
    return written
