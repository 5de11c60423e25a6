"""The paper's online sampler (Algorithm 1): temporal superpixels, mapping, merge-and-split,
one light per stratum.

Registered as the online method ``tsp``::

    sampler = mi_tspenv.OnlineSampler("tsp", n_superpixels=300, track_splits=True)
    res = sampler.step(frame)      # FrameLights: lights, labels, stats, timings_ms
    paper = mi_tspenv.OnlineSampler("tsp", preset="paper")   # the paper's algorithm, literally
"""

from __future__ import annotations

import time
from dataclasses import fields, replace

import numpy as np

from ..lights import FrameLights, LightSet, lights_from_labels, subpixel_directions
from ..methods import register_online
from ..sphere import flat_solid_angles, luminance, pixel_directions
from .resolution import (
    ResolutionParams,
    anchor_directions,
    full_resolution_lights,
    nearest_labels,
    working_frame,
)
from .strata import WINDOW_ROWS, Strata, StrataParams, StrataState, build_strata, cut_spread
from .superpixels import SuperpixelParams, TemporalSuperpixels
from .target import TargetParams, TargetState, apply_target

#: Preset name -> parameters it sets (explicit parameters override them). ``default``: every
#: measured remedy on (the dataclasses' defaults); ``paper``: the paper's algorithm as literally
#: as this implementation allows -- no tracked split parts, the split mean recomputed before
#: every split, the plain k-center, Eq. 8 on each mapped set as a whole, no flicker remedy.
PRESETS: dict[str, dict] = {
    "default": {},
    "paper": {"track_splits": False, "steady_split": False, "weighted_split": False,
              "eq8_whole_set": True, "subpixel_directions": False, "track_hysteresis": None,
              "steady_generators": False, "subpixel_flow": False, "steady_merge": False,
              "reseed_local": None, "relit_merge_base": False,
              "merge_cap": False, "flow_gate": None, "smooth_compactness": None,
              "flow_still": None},
}


@register_online("tsp")
class TSPSampler:
    """Online, temporally coherent sampling of an environment sequence (the paper's method).

    Parameters
    ----------
    preset
        ``"default"`` or ``"paper"`` (:data:`PRESETS`): the starting values of the parameters.
    **params
        Any field of :class:`~mi_tspenv.tsp.superpixels.SuperpixelParams` (``n_superpixels``,
        ``compactness``, ``smooth_compactness``, ``smooth_span``, ``smooth_rule``,
        ``smooth_level``, ``smooth_neighbours``, ``n_iter_first``,
        ``n_iter``, ``hysteresis``, ``track_hysteresis``, ``hysteresis_contrast``,
        ``subpixel_flow``, ``subpixel_flow_min``, ``flow_gate``, ``flow_gate_min``,
        ``death_fraction``, ``birth_fraction``, ``birth_contrast``, ``flow_preset``,
        ``flow_rows``, ``flow_refinement``, ``flow_stride``, ``flow_descent``, ``flow_pad``,
        ``flow_still``, ``flow_still_levels``, ``flow_still_max``, ``reseed_threshold``,
        ``reseed_local``, ``reseed_all``,
        ``reseed_sign``, ``horizon_density``, ``horizon_band``, ``horizon_side``) or of
        :class:`~mi_tspenv.tsp.strata.StrataParams` (``a``, ``b``, ``alpha``, ``beta``,
        ``intensity_eps``, ``epsilon``, ``max_iter``, ``map_merged``, ``track_splits``,
        ``weighted_split``, ``steady_split``, ``max_lights``, ``eq8_whole_set``,
        ``subpixel_directions``, ``decision_hysteresis``, ``steady_generators``,
        ``steady_merge``, ``relit_merge_base``, ``merge_cap``, ``stable_recut``,
        ``relative_importance``,
        ``max_count_drop``, ``direction_window``, ``direction_window_min``,
        ``direction_window_flow``, ``spread_split``),
        with the paper's values as defaults but the flicker remedies below and ``hysteresis``,
        ``birth_contrast``, ``track_splits``, ``weighted_split`` and ``steady_split``, which go
        beyond the paper (each field's docstring says how), or of
        :class:`~mi_tspenv.tsp.resolution.ResolutionParams` (``work_rows``, ``refine_boundaries``):
        frames taller than ``work_rows`` are sampled at that working resolution and their strata
        brought back to the input pixels, whose powers make the lights
        (:mod:`~mi_tspenv.tsp.resolution`), or of
        :class:`~mi_tspenv.tsp.target.TargetParams` (``target_error``, ``error_normals``): the
        strata merged or split until the irradiance error is at or below ``target_error``
        (:mod:`~mi_tspenv.tsp.target`). The flicker remedies (``subpixel_directions``,
        ``track_hysteresis`` with ``hysteresis_contrast``, ``steady_generators``,
        ``steady_merge``, ``reseed_local``, ``relit_merge_base``, ``subpixel_flow`` with
        ``subpixel_flow_min``, ``merge_cap``, ``flow_gate`` with ``flow_gate_min``,
        ``smooth_compactness`` with ``smooth_rule``, ``smooth_level`` and
        ``smooth_neighbours``) are on by default and off in ``preset="paper"``, as is
        ``flow_still`` (no flow on still frames: a saving of time);
        ``decision_hysteresis``, ``relative_importance``,
        ``max_count_drop``, ``direction_window``, ``stable_recut``, ``spread_split``,
        ``horizon_density`` and the flow's ``flow_refinement``, ``flow_stride``,
        ``flow_descent`` and ``flow_pad`` are off (measured mixed or no better, or not
        judged on every case);
        ``results/FLICKER.md`` has what each one measurably does (``smooth_compactness``,
        judged on the rendered coherence study: its docstring).

    Notes
    -----
    A frame identical (bit for bit) to the previous one gives the previous strata and lights
    again, at no cost: nothing in it is new to track. After a scene cut or a motion the flow
    could not follow, the superpixels are seeded afresh and the strata start over (no mapping
    from the previous frame): ``stats["reseeded"]`` says so, and ``stats["flow_residual"]`` is
    the measure that decided (:func:`~mi_tspenv.tsp.flow.flow_residual`);
    ``stats["flow_still"]`` says whether the flow was taken as zero without running DIS
    (``flow_still``). Besides the lights, :meth:`step` keeps the last frame's intermediate
    results for pictures: ``last_superpixels`` and ``last_strata`` (their label maps at the
    input resolution).
    """

    def __init__(self, preset: str = "default", **params) -> None:
        if preset not in PRESETS:
            raise ValueError(f"preset: unknown {preset!r} (choose from {', '.join(PRESETS)})")
        params = {**PRESETS[preset], **params}
        sp_names = {f.name for f in fields(SuperpixelParams)}
        st_names = {f.name for f in fields(StrataParams)}
        res_names = {f.name for f in fields(ResolutionParams)}
        tg_names = {f.name for f in fields(TargetParams)}
        unknown = set(params) - sp_names - st_names - res_names - tg_names
        if unknown:
            raise ValueError(f"tsp: unknown parameter(s) {', '.join(sorted(unknown))}")
        self.sp_params = SuperpixelParams(**{k: v for k, v in params.items() if k in sp_names})
        self.st_params = StrataParams(**{k: v for k, v in params.items() if k in st_names})
        self.res_params = ResolutionParams(**{k: v for k, v in params.items()
                                              if k in res_names})
        self.target_params = TargetParams(**{k: v for k, v in params.items() if k in tg_names})
        self._target_state = TargetState()
        self.superpixels = TemporalSuperpixels(self.sp_params)
        self.state = StrataState()
        self._next_id = 0
        self._half_ids: dict[int, int] = {}  # spread_split: the cut strata's new ids
        self._pictures: tuple | None = None  # (superpixels, strata, input height)
        self._last: FrameLights | None = None
        self._last_frame: np.ndarray | None = None
        self._last_params: StrataParams | None = None

    def _new_id(self) -> int:
        self._next_id += 1
        return self._next_id - 1

    def step(self, frame: np.ndarray, n_lights: int | None = None) -> FrameLights:
        """Strata and lights of the next frame.

        Parameters
        ----------
        frame
            ``(H, 2H, 3)`` float32 radiance, finite and non-negative.
        n_lights
            Optional cap on the number of lights for this frame (overrides ``max_lights``).
        """
        params = self.st_params
        if n_lights is not None:
            params = replace(params, max_lights=int(n_lights))
        if (self._last is not None and params == self._last_params
                and _same_frame(frame, self._last_frame)):
            return self._repeat()
        h, w = frame.shape[:2]
        t0 = time.perf_counter()
        work = working_frame(frame, self.res_params)
        t_reduce = time.perf_counter() - t0
        lum2d = luminance(work)
        sp = self.superpixels.step(work, lum2d)
        if self.superpixels.reseeded:
            self.state = StrataState()
        reseed = {"reseeded": self.superpixels.reseeded,
                  "flow_residual": self.superpixels.flow_residual,
                  "flow_still": self.superpixels.flow_skipped}
        lum = lum2d.ravel()
        sa_pix = flat_solid_angles(work.shape[0])
        timings = dict(self.superpixels.timings_ms)
        if not (lum * sa_pix).sum() > 0:
            self.state = StrataState()
            res = FrameLights(LightSet.empty(), np.full((h, w), -1, np.int32),
                              {"n_superpixels": int(sp.ids.size), "n_strata": 0, "black": True,
                               **reseed},
                              timings)
        else:
            strata, self.state = build_strata(lum, sa_pix, sp.labels, sp.ids, self.state,
                                              params, self._new_id, sp.reseeded > 0,
                                              self.superpixels.last_flow, sp.adjacency)
            t2 = time.perf_counter()
            sub, gain = params.subpixel_directions, 1.0
            win, wmin = window_in_pixels(params, work.shape[0]) if sub else (0, 0.0)
            if win > 0 and params.direction_window_flow > 0:
                gain = window_flow_gain(self.superpixels.last_flow, params.direction_window_flow
                                        * work.shape[0] / WINDOW_ROWS)

            def make(lab: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, LightSet]:
                if work is frame:
                    dirs = (subpixel_directions(frame, lab, len(ids), win, wmin, gain)
                            if sub else None)
                    return lab, lights_from_labels(frame, lab, ids, dirs)
                full, ls = full_resolution_lights(lab, ids, work, frame,
                                                  self.res_params.refine_boundaries)
                if sub:  # the sub-pixel directions of the strata at the input resolution
                    ls.directions = subpixel_directions(frame, full, len(ls.ids), win, wmin,
                                                        gain, window_labels=lab)
                return full, ls

            cut_labels, cut_ids = strata.labels, strata.ids
            if params.spread_split is not None:
                cut_labels, cut_ids = cut_spread(lum, sa_pix, strata.labels, strata.ids,
                                                 params.spread_split, self._half_ids,
                                                 self._new_id, params.max_lights)
            target_stats = {}
            if self.target_params.target_error is None:
                labels, lights = make(cut_labels, cut_ids)
            else:
                centres = (None if sub else pixel_directions(h) if work is frame
                           else anchor_directions(work.shape[0], h))
                labels, lights, target_stats, self._target_state = apply_target(
                    work, cut_labels, cut_ids, self.target_params, self._target_state,
                    make, centres, self._new_id, params.max_lights, source=frame)
                timings["target"] = (time.perf_counter() - t2) * 1e3
            if work is not frame:
                timings["reduce"] = t_reduce * 1e3
            timings.update(strata.timings_ms, lights=(time.perf_counter() - t2) * 1e3)
            self._pictures = (sp, strata, h)
            stats = dict(strata.stats, n_superpixels=int(sp.ids.size), births=sp.births,
                         deaths=sp.deaths, **reseed, **target_stats)
            if win > 0:  # the share of the window the directions took (window_flow_gain)
                stats["window_gain"] = gain
            res = FrameLights(lights, labels, stats, timings)
        self._last, self._last_params = res, params
        if self._last_frame is not None and self._last_frame.shape == frame.shape \
                and self._last_frame.dtype == frame.dtype:
            np.copyto(self._last_frame, frame)  # into the last copy: no new pages
        else:
            self._last_frame = frame.copy()
        return res

    @property
    def last_superpixels(self):
        """The last frame's :class:`~mi_tspenv.tsp.superpixels.Superpixels` (None before any),
        labels at the input resolution."""
        if self._pictures is None:
            return None
        sp, _, h = self._pictures
        return sp if sp.labels.shape[0] == h else replace(sp, labels=nearest_labels(sp.labels, h))

    @property
    def last_strata(self) -> Strata | None:
        """The last frame's :class:`~mi_tspenv.tsp.strata.Strata` (None before any), label
        maps at the input resolution."""
        if self._pictures is None:
            return None
        _, st, h = self._pictures
        if st.labels.shape[0] == h:
            return st
        return replace(st, labels=nearest_labels(st.labels, h),
                       mapped_regions=nearest_labels(st.mapped_regions, h),
                       merged_regions=nearest_labels(st.merged_regions, h))

    def _repeat(self) -> FrameLights:
        """The previous result again, for a frame identical to the previous one."""
        last = self._last
        stats = dict(last.stats, unchanged=True, reseeded=False)
        return FrameLights(last.lights, last.labels, stats, {k: 0.0 for k in last.timings_ms})


def _same_frame(a: np.ndarray, b: np.ndarray) -> bool:
    """``numpy.array_equal(a, b)``, which for frames that differ (nearly always) mostly looks
    at every 61st value only."""
    if a.shape != b.shape:
        return False
    return bool(np.array_equal(a.ravel()[::61], b.ravel()[::61]) and np.array_equal(a, b))


def window_in_pixels(params: StrataParams, rows: int) -> tuple[int, float]:
    """``direction_window`` and ``direction_window_min`` (in pixels of a map of
    :data:`~mi_tspenv.tsp.strata.WINDOW_ROWS` rows) in pixels of a map of ``rows`` rows, the
    working resolution: the radius ``round(r rows / WINDOW_ROWS)`` (0: no window) and the least
    stratum ``direction_window_min (2r + 1)^2 (rows / WINDOW_ROWS)^2`` pixels, the arguments of
    :func:`~mi_tspenv.lights.subpixel_directions`. At ``WINDOW_ROWS`` rows they are
    ``r`` and ``direction_window_min (2r + 1)^2``."""
    scale = rows / WINDOW_ROWS
    radius = int(round(params.direction_window * scale))
    least = params.direction_window_min * (2 * params.direction_window + 1) ** 2 * scale ** 2
    return radius, least


def window_flow_gain(flow: np.ndarray | None, scale: float) -> float:
    """The share of :func:`~mi_tspenv.lights.subpixel_directions`' window a frame's directions
    take (``StrataParams.direction_window_flow``): 0 while the median length of the flow the
    superpixels were carried with is at most ``scale`` pixels (and with no flow: the first
    frame, a reseed), rising linearly to 1 at ``2 scale``.

    The median is computed only on the ramp: when more than half of the vectors are shorter
    than ``scale`` by a margin (``1e-5`` relative, far above the rounding of their squared
    lengths and of ``numpy.hypot``), so are the two middle lengths and their mean, and the gain
    is 0; when more than half are longer than ``2 scale`` by that margin, it is 1."""
    if flow is None:
        return 0.0
    fx, fy = flow[..., 0], flow[..., 1]
    square = fx * fx + fy * fy
    half = fx.size // 2
    if np.count_nonzero(square <= (scale * (1.0 - 1e-5)) ** 2) > half:
        return 0.0
    if np.count_nonzero(square >= (2.0 * scale * (1.0 + 1e-5)) ** 2) > half:
        return 1.0
    length = float(np.median(np.hypot(fx, fy)))
    return min(max(length / scale - 1.0, 0.0), 1.0)
