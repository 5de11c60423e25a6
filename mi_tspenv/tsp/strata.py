"""Strata of balanced importance: the adaptive merge-and-split of Algorithm 2 and the mapping of
Section 3.3.

Importance (Eq. 1) is ``Gamma(L, dw) = L^a dw^b`` with ``L`` the integrated luminance
``sum(Y_p dOmega_p)`` of a region and ``dw`` its solid angle. One frame is processed as:

1. **Mapping (3.3).** Every region merged on the previous frame is a set of superpixel labels.
   The superpixels with those labels on this frame are merged again -- the largest connected
   set of the candidates ``R`` that satisfy Eq. 8, ``Gamma_R^t <= Gamma_a^{t-1}`` -- and the
   result keeps its id. (The paper maps only merged regions; with ``track_splits`` the parts
   of split regions are tracked too: a region that is split again is cut around the previous
   parts' centres, moved with their superpixel, and those parts keep their ids.)
2. **Merge** (Eqs. 2-5). With ``Gamma_a`` the mean importance, every region with
   ``Gamma < alpha min(Gamma_a^{t-1}, Gamma_a^t)`` is merged (with ``steady_merge``, the
   default, ``Gamma_a^{t-1}`` is the base the previous frame's merge used, scaled by the change
   of brightness on a frame relit abruptly: ``relit_merge_base``), lowest first, into
   the neighbour ``j*`` minimising ``Gamma(L_i + L_j, dw_i + dw_j)`` among those whose mean
   intensity differs by less than ``intensity_eps`` (Eq. 5).
3. **Split** (Eqs. 6-7). With ``Gamma_a`` recomputed, every region with ``Gamma > beta Gamma_a``
   that was never merged is cut by Hochbaum-Shmoys k-center into
   ``N = min(floor(Gamma / Gamma_a), M)`` parts (``M`` its pixel count).
4. Repeat 2-3 until ``|Gamma_a - Gamma_an| <= epsilon Gamma_a`` or ``max_iter`` rounds.

Merged regions are never split, and parts of split regions are never merged (the paper demands
no intersection between the two sets), which also makes the iteration settle. So that no merge
makes a region the split test would cut unsplittable, a merge above the split threshold is not
made (``merge_cap``).

Where the paper is silent we chose:

- Eq. 5's intensity is ``log(1 + (L / dw) / Y_mean)`` (the mean radiance of the region against
  the frame's mean luminance): a threshold on raw HDR radiance would mean something else in
  every frame. ``intensity_eps = 1`` lets regions within a factor of about e merge.
- The convergence threshold ``epsilon`` is relative to ``Gamma_a``.
- Eq. 8 is applied to each candidate superpixel ``R`` of a mapped set by default: the paper
  introduces it so that a highlight appearing inside a previously merged area is not merged
  away, and that is what the per-candidate test does. ``eq8_whole_set`` tests the set as a
  whole instead (the literal reading, ``preset="paper"`` of the sampler).
- A mapped set whose superpixels are no longer connected keeps only its largest connected part.
- Ids: a stratum keeps its id while it is the same superpixel, the same mapped merged set, or
  (``track_splits``) the same tracked part; a merge keeps the id of its tracked participant
  (the larger one when both are); every other stratum gets an id never used before.
- ``max_lights`` (optional) caps the count: the least important regions are merged (Eq. 4,
  ignoring Eq. 5) until it holds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cache, cached_property
from itertools import chain
from typing import NamedTuple

import numpy as np

from ..sphere import (
    direction_factors,
    find_sorted,
    label_adjacency,
    pixel_directions,
    unique_inverse,
)
from .superpixels import _mean, enforce_connectivity

#: The map height (rows) whose pixels are the unit of ``StrataParams.direction_window``,
#: ``direction_window_min`` and ``direction_window_flow``: 180 / 64 = 2.8125 degrees, a pixel
#: of the 128x64 maps the coherence study chose them on; at any other working resolution
#: :mod:`~mi_tspenv.tsp.sampler` converts them, so the window covers the same angle there.
WINDOW_ROWS = 64


@cache
def _kernels():
    """:mod:`._strata_kernels`, imported on the first call (numba loads lazily) and kept: an import
    statement in each function that uses a kernel cost 2-4 us a call, tens of calls a frame."""
    from . import _strata_kernels

    return _strata_kernels


@cache
def _superpixel_kernels():
    """:mod:`._superpixel_kernels` (its ``region_sums``), as :func:`_kernels`."""
    from . import _superpixel_kernels

    return _superpixel_kernels


@dataclass
class StrataParams:
    """Parameters of the adaptive merge-and-split (paper defaults).

    Attributes
    ----------
    a, b
        Exponents of Eq. 1 (the paper's, from Agarwal et al.'s visibility analysis). A larger
        ``b`` weighs area more, but it does not cut the large uniform strata that hold
        ``sunsky``'s RMSE (see ``spread_split``): the coherence study's ``sunsky-spheres``
        over turns -1, 0, 1 (``--tsp-params b=0.4``, ``b=0.5``; Dec 24 16:51-17:01 UTC) gives
        312.7 / 316.5 lights (306.8 at 0.25) and RMSE against one light per pixel 0.02895 /
        0.02873 (0.02958), above the best rival's 0.02118 / 0.02101 at every turn.
    alpha
        Merge threshold factor of Eq. 3.
    beta
        Split threshold factor of Eq. 6.
    intensity_eps
        Threshold of Eq. 5 on the difference of log mean intensities.
    epsilon
        Convergence threshold on ``|Gamma_a - Gamma_an| / Gamma_a`` (Algorithm 2, line 17).
    max_iter
        Iteration guard of Algorithm 2.
    map_merged
        Map merged regions from the previous frame (Section 3.3).
    track_splits
        Beyond the paper: keep the parts of split regions tracked across frames.
    max_lights
        Optional cap on the number of strata.
    weighted_split
        Beyond the paper: the k-center of a split weighs each pixel's distance by its
        integrated luminance, so a region that is not of uniform intensity (a glow, a light
        with a halo) gets more, smaller parts where it is bright; on a uniform region it is
        the plain k-center. ``False``: the paper's plain k-center.
    steady_split
        The split test and Eq. 7 compare with ``max(Gamma_a, Gamma_a of the frame's first
        split)``, so the mean used for splitting never falls within a frame. Literally
        (``False``), every split lowers ``Gamma_a`` (Eq. 7 makes parts of about
        ``Gamma_a N^(-1/4)``), which passes more regions the next round: on a frame whose
        superpixels are not of uniform intensity (a twilight sky) the iteration cascades
        towards one stratum per pixel until ``max_iter`` stops it.
    eq8_whole_set
        Eq. 8 tested on each mapped set as a whole (the set is merged again only when the
        importance of all its present superpixels together is at most ``Gamma_a^{t-1}``),
        the literal reading; ``False`` (default): per candidate superpixel (see the module
        docstring).
    subpixel_directions
        Flicker remedy: each light sits at the point of its stratum closest to the stratum's
        luminance-weighted mean direction (:func:`~mi_tspenv.lights.subpixel_directions`),
        not at a pixel centre, so it moves continuously with the content.
    decision_hysteresis
        Flicker remedy ``h``: a region that kept its id from the previous frame (a tracked
        superpixel or part) is merged only below ``1 / (1 + h)`` times Eq. 3's threshold and
        split only above ``1 + h`` times Eq. 6's, and a tracked split stays split down to
        ``1 / (1 + h)`` times its test, so a region near a threshold does not flip between
        merged, whole and split from frame to frame. 0 (default): the paper's tests. Measured
        (128x64, 30 frames, with the other remedies): more ids kept (``room`` 0.918 -> 0.942)
        but fewer lights and a higher E(t) on ``room`` and ``museum.exr`` turning (+15 %, +7 %),
        a lower one on ``sunsky`` (-20 %): not a remedy on balance.
    steady_generators
        Flicker remedy (with ``track_splits``): the parts of a split superpixel are cut again on
        the next frame around the k-center generators they were cut around (moved with the
        superpixel), not around their centroids. Seeding with the centroids is one Lloyd step
        per frame: the parts keep drifting on a still scene, moving power and direction
        between neighbouring lights.
    relative_importance
        Flicker remedy: ``Gamma_a^{t-1}`` is scaled by ``(L^t / L^{t-1})^a`` (``L``: the
        frame's integrated luminance) wherever this frame compares with it (Eqs. 3 and 8, the
        tracked parts), so a change of brightness alone is not a change of importance
        (:func:`previous_mean`).
    max_count_drop
        Flicker remedy ``d``: the merges of Eq. 3 stop once the frame has
        ``ceil((1 - d) N^{t-1})`` regions (``N^{t-1}``: the previous frame's count), so the
        count falls by at most about that fraction a frame (mapping and the tracked parts
        still change it). None (default): no floor.
    steady_merge
        Flicker remedy: Eq. 3's base ``min(Gamma_a^{t-1}, Gamma_a^t)`` takes, for
        ``Gamma_a^{t-1}``, the base the previous frame's last merge used (scaled as
        ``Gamma_a^{t-1}`` is) instead of its final mean. The final mean is above it (merging
        raises the mean: fewer regions, and ``Gamma`` grows faster than additively), so with
        the paper's rule every frame merges at a higher threshold than the last and the count
        ratchets down on a smooth sky (``sunsky``: 359 -> 18 lights over 30 frames).
    relit_merge_base
        Flicker remedy (with ``steady_merge``): on a frame relit abruptly -- one whose
        superpixels were re-seeded in part (``reseed_local``: a lamp switched on or off) --
        the steady base of Eq. 3 is scaled by the frame's change of integrated luminance,
        ``(L^t / L^{t-1})^a``. The steady base is a running minimum since the last full
        re-seed (each frame's is ``min`` of the last one's and its own mean), so after a dark
        frame the lit frames that follow kept its level and merged nothing: on ``switch``
        (128x64) the count ran 222 -> 404 -> 600 until the next full re-seed reset it to 148
        (mean ``|dn|`` 164.9 lights a frame). Frames that change smoothly are untouched (on a
        brightening sky the running minimum holds the dawn frame's level; scaling it there as
        well, measured, cuts ``sunsky``'s count from about 300 to 114 and loses its E(t) to
        STS's at the same count: ``results/FLICKER.md``).
    merge_cap
        Beyond the paper (off in ``preset="paper"``): a region is not merged into a neighbour
        when the merge would be more important than the split test's threshold
        ``beta Gamma_a`` (``Gamma_a`` the mean importance before the merge phase). Merged
        regions are never split, so such a merge made one light of a region the split test
        says needs many: on ``room`` (128x64, ``hysteresis_contrast`` 10) the floor lamp's
        superpixel merged with a neighbour, one light with 42 times the mean importance (a
        rendered frame's RMSE 0.72 instead of 0.02). Flicker probe, all nine cases: within
        3 % of the same settings without it (``hall.hdr`` 0.5 deg 0.00118 -> 0.00115,
        ``room`` 0.00384 -> 0.00383).
    stable_recut
        Flicker remedy, measured and left off (with ``track_splits``): a superpixel split into
        parts on the previous frame and cut again into as many of them (or fewer) keeps the
        previous cut -- every pixel that was in one of its parts (carried by the superpixels'
        flow) stays in that part, the pixels it gained go to the nearest moved generator, a
        part left with no pixel (they went to another superpixel) takes the one nearest its
        generator -- instead of the k-center cut from scratch, whose parts of a few pixels
        jump by pixels under one id; the previous cut is kept only while none of its parts is
        above the split test's threshold or more important than the fresh cut's most important
        part. Measured (flicker probe, 128x64, 30 frames): E(t) ``room`` 0.00502 -> 0.00506
        (285 lights instead of 299), ``museum.exr`` 2 deg 0.00292 -> 0.00284 (229 instead of
        215, rising 205 -> 249 over the frames). Without the guard the previous cut is kept
        whenever it can be: ``room`` 0.00432, ``museum`` 2 deg 0.00251, ``hall.hdr`` 2 deg
        0.00384 -> 0.00375, but the count runs away on a turning map (``museum`` 2 deg 208 ->
        411 over 30 frames; the parts it leaves unbalanced are split further and never
        merged), and E(t) falls as fast with the count alone (``alpha=0.42`` on ``room``:
        0.00398 at 375 lights; ``alpha=0.3`` on ``museum`` 2 deg: 0.00161 at 498).
    direction_window
        With ``subpixel_directions``: each pixel weighs the light's mean direction by the
        share of its ``(2r + 1)^2`` window in its own stratum
        (:func:`~mi_tspenv.lights.subpixel_directions`); 0 (default): off. ``r`` is in pixels
        of a :data:`WINDOW_ROWS`-row map (2.8125 degrees), so the window covers the same angle
        at every resolution: ``round(r rows / 64)`` pixels of the working resolution, where the
        window is counted (:func:`~mi_tspenv.tsp.sampler.window_in_pixels`; above ``work_rows``
        an input pixel takes the window of the working pixel it lies in). Measured not to help
        (``room`` E(t) 0.00536 -> 0.00530, ``museum`` 2 deg 0.00271 -> 0.00273). Coherence
        probe (the study's four-tap blend of tsp's lights against one light per pixel, 128x64,
        24 frames), E(t) off -> 2: ``hall.hdr`` 2 deg 0.002600 -> 0.002528 (E(t)/mean 0.006848
        -> 0.006643), ``flame`` 0.000682 -> 0.000648, ``room`` 0.004895 -> 0.004774, but
        ``museum.exr`` 0.5 deg 0.000427 -> 0.000450, ``sun`` 0.000674 -> 0.000702, ``museum``
        2 deg 0.001050 -> 0.001067. What it trades: the plain mean is the one direction that
        keeps a stratum's first moment (power times mean direction) whatever its boundary, so
        a pixel changing stratum leaves the light set's first moment unchanged; the window
        smooths each light's path but breaks that (the set's first moment's frame-to-frame
        error, relative: ``museum`` 0.5 deg 4.2e-4 -> 6.4e-4, ``hall`` 2 deg 4.9e-4 -> 7.7e-4,
        ``sun`` 1.1e-4 -> 1.9e-4), and which wins depends on the map, not on the strata's sizes
        or how peaked they are (gating by either moves the gain and the loss together).
    direction_window_min
        With ``direction_window``: a stratum of fewer than ``direction_window_min (2r + 1)^2``
        pixels (of a :data:`WINDOW_ROWS`-row map: that times ``(rows / 64)^2`` working pixels)
        keeps the plain mean direction; 0 (default): every stratum takes the window.
        Probe at 1 (r = 2): ``hall`` 2 deg E(t) 0.002551 (E(t)/mean 0.006734), ``museum`` 2 deg
        0.001050 (= off), ``sun`` 0.000689, ``museum`` 0.5 deg 0.000447 (still +4.7 %).
    direction_window_flow
        With ``direction_window``: the window's factor is scaled by
        :func:`~mi_tspenv.tsp.sampler.window_flow_gain` of the flow the superpixels were carried
        with: none while the frame's median flow is at most this many pixels of a
        :data:`WINDOW_ROWS`-row map a frame (``rows / 64`` times as many working pixels), all
        of it from twice that; 0 (default): always all of it. At 0.2 with
        ``direction_window_min`` 1 the window acts on the fast turntables only (median flow
        at 128x64 0.44-1.0 px a frame at 2 deg, 0.15-0.20 at 0.5 deg, below 0.19 on
        ``flame``, ``sun``): probe E(t) (E(t)/mean)
        ``hall`` 2 deg 0.002563 (0.006761), ``museum`` 2 deg 0.001053, the slow cases as off.
        Rendered coherence study, all nine cases (``python scripts/coherence_study.py --data
        ../shared/data --tsp-params direction_window=2,direction_window_min=1,
        direction_window_flow=0.2``): targets 50 -> 52 of 54, ``hall`` 2 deg E(t)/mean 0.006848
        -> 0.006761 (STS 0.006792), against ``envmap`` 0.007528 -> 0.00745 (0.00748); at most
        0.4 % worse anywhere (``room``'s RMSE against one light per pixel 0.03543 -> 0.03557).
        Cost (V = window 2, min 1, flow 0.2 against the default, tsp's CPU per frame,
        interleaved): 1.01-1.03x at 128x64, 0.97-1.06x at 256x128, 1.00-1.07x at 1024x512
        (``hall`` 2 deg, ``flame``). Left off: on settings it was not chosen on (the same
        study with ``--turntable-degrees 1``, and with ``--env-res 256x128``, with and without
        those ``--tsp-params``) it is better on ``museum`` 1 deg (E(t) against one light per
        pixel 0.0006381 -> 0.0006299) and on both 2 deg turntables at 256x128 (``hall``
        0.002551 -> 0.002534, ``museum`` 0.001179 -> 0.001166), but worse on ``hall`` 1 deg
        (0.001132 -> 0.001144, RMSE 0.01706 -> 0.01716): about 1 % of either sign by map;
        and at 256x128 ``hall`` 2 deg misses its E(t) targets by 4-6 % with or without it.
    spread_split
        Off by default (None). ``k > 0``: after the merge-and-split, every stratum whose
        power-weighted angular spread is above ``k`` times the frame's mean is cut in two
        across its principal axis (:func:`cut_spread`), for the lights only (the next frame
        maps and merges the uncut strata; a cut stratum's half keeps its id while it is cut on
        consecutive frames). A point light at a stratum's mean leaves out of a glossy lobe
        what the stratum spreads around it; on ``sunsky`` one 16-22-pixel stratum of uniform
        radiance at the horizon behind the camera, where the gold sphere magnifies the
        horizon most, held most of tsp's RMSE against one light per pixel (making it exact:
        frame 10 0.0526 -> 0.0204), at an importance ``Gamma`` of 0.8-1.2 ``Gamma_a`` that
        Eqs. 6-7 never cut. Measured on ``sunsky`` (the coherence study's renders, texel
        lights at 16 spp against one light per pixel, the map turned by -1, 0 and 1 columns,
        the rest the defaults; STS at tsp's count): ``k = 1.2``: 306.8 -> 388.6 lights, RMSE
        0.02958 -> 0.01417 (STS at the same counts 0.02155 -> 0.01930), below STS at every turn
        (0.01331, 0.01619, 0.01301 against 0.02008, 0.01862, 0.01920), E(t) 0.001363 ->
        0.001238 (STS 0.001983); ``k = 1.5``: 356.1 lights, 0.01997 (STS 0.02091), above STS at
        one turn; ``k = 2``: 330.4 lights, 0.02521 (best rival 0.02070), and ``k = 3``: 311.8
        lights, 0.02895 (0.02105), above the best rival at every turn (Dec 24 16:33-16:40
        UTC); the same lights as superpixels (``n_superpixels=350``, 356.8 lights): 0.01990
        (STS 0.02091), above STS at one turn. All six cases of issue 10's remaining work
        (``python scripts/coherence_study.py --data ../shared/data --cases
        sunsky-spheres,sun-spheres,flame-grace_flame,room-reading_room,museum-2deg,hall-2deg
        --shift-columns=-1,0,1 --tsp-params spread_split=1.2``, its tsp and baseline rows, Dec
        24 13:42-14:21 UTC; means over the turns): ``sunsky``'s RMSE against one light per
        pixel met at 3 of 3 turns (best rival 0.02135 -> 0.0193), against ``envmap`` still
        missed (0.09303 -> 0.08861, HSW 0.0851 -> 0.08093); ``sun``'s E(t) against one light
        per pixel 0.000642 -> 0.000500; ``museum`` 2 deg E(t) -17 %, RMSE -37 %; ``hall``
        2 deg -16 %, -17 %; ``room`` E(t) +0.2 %, RMSE -16 %; ``flame`` -5.6 %, -24 %. But the
        lights it adds (``sunsky`` +27 %, ``flame`` +34 %, ``hall`` +36 %, ``room`` +29 %) are
        every baseline's budget too, and where the cut strata are not what limits tsp the
        baselines gain more (``flame``'s best E(t) of q2-tree and STS -42 %): 102 -> 81 of the
        108 targets over the turns (``flame``'s E(t) lost at every turn, ``hall`` 2 deg and
        ``room`` at some). Hence off. Nor does it pay at about the default's count: with
        fewer superpixels to make up for the cut strata (``--tsp-params
        spread_split=1.2,n_superpixels=230``, the same six cases and turns, Dec 24
        16:07-16:32 UTC) the counts are ``sunsky`` 306.8 -> 298.8, ``sun`` 176.7 -> 181.1,
        ``room`` 262.8 -> 287.8, ``hall`` 2 deg 273.3 -> 300.4, ``museum`` 2 deg 230.2 ->
        270.4 and ``flame`` 47.5 -> 68.1 (its count is set by the merge-and-split, not by
        ``n_superpixels``), and 65 of the 108 targets are met: ``room``'s E(t) against one
        light per pixel +50 % (0.00408 -> 0.00610), ``hall`` 2 deg's +12 %, ``flame``'s E(t)
        lost at every turn, ``sunsky``'s RMSE against one light per pixel met at 2 of 3
        turns (0.02958 -> 0.02143, best rival 0.02201). Cost, with ``k = 1.2`` (the cuts in
        three numba kernels; ``python scripts/bench.py --resolutions 128x64,256x128,1024x512
        --methods tsp,q2tree --memory none --no-render --flow-rows-change off --tsp-variant
        spread_split=1.2``, Dec 24 16:48 UTC, ``flame``, ``room``, ``sunsky``): tsp's CPU per
        frame 1.08-1.11x at 128x64, 1.10-1.11x at 256x128 and 1.03-1.05x at 1024x512, with
        30-37 % more lights (the numpy cuts before them:
        1.33x on ``sunsky`` and 1.40x on ``flame`` at 128x64).
    """

    a: float = 1.0
    b: float = 0.25
    alpha: float = 0.5
    beta: float = 2.0
    intensity_eps: float = 1.0
    epsilon: float = 1e-2
    max_iter: int = 20
    map_merged: bool = True
    track_splits: bool = True
    max_lights: int | None = None
    weighted_split: bool = True
    steady_split: bool = True
    eq8_whole_set: bool = False
    subpixel_directions: bool = True
    decision_hysteresis: float = 0.0
    steady_generators: bool = True
    relative_importance: bool = False
    max_count_drop: float | None = None
    steady_merge: bool = True
    direction_window: int = 0
    direction_window_min: float = 0.0
    direction_window_flow: float = 0.0
    relit_merge_base: bool = True
    merge_cap: bool = True
    stable_recut: bool = False
    spread_split: float | None = None


@dataclass
class StrataState:
    """What one frame's strata leave for the next frame.

    Attributes
    ----------
    gamma_a
        Final mean importance ``Gamma_a^{t-1}``.
    group_ids, group_labels, group_bounds
        The merged regions: ``(G,)`` int64 stratum id of each, and the persistent superpixel
        labels of region ``g``, ``group_labels[group_bounds[g]:group_bounds[g + 1]]``.
    single_labels, single_ids
        ``(S,)`` int64: the persistent labels of the superpixels that were a stratum alone,
        increasing, and the id of each one's stratum.
    part_labels, part_bounds, part_ids, part_dirs
        The split parts by superpixel: ``(U,)`` int64 the persistent labels of the superpixels
        that were split, increasing; superpixel ``u``'s parts are
        ``part_bounds[u]:part_bounds[u + 1]`` of ``part_ids`` (``(Q,)`` int64, their stratum
        ids) and ``part_dirs`` (``(Q, 3)``, their generators or centroids).
    centroid_labels, centroids
        ``(K,)`` int64 persistent labels of the superpixels, increasing, and ``(K, 3)`` the
        mean direction of each.
    part_map
        ``(P,)`` int64: the id of the split part holding each pixel, -1 outside split parts
        (for ``stable_recut``).
    total
        The frame's integrated luminance (for ``relative_importance``).
    n_strata
        The frame's count of strata (for ``max_count_drop``).
    merge_base
        Eq. 3's base ``min(Gamma_a^{t-1}, Gamma_a^t)`` of the frame's last merge phase (for
        ``steady_merge``).
    """

    gamma_a: float | None = None
    total: float | None = None
    n_strata: int | None = None
    merge_base: float | None = None
    group_ids: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    group_labels: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    group_bounds: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    single_labels: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    single_ids: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    part_labels: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    part_bounds: np.ndarray = field(default_factory=lambda: np.zeros(1, np.int64))
    part_ids: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    part_dirs: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    centroid_labels: np.ndarray = field(default_factory=lambda: np.empty(0, np.int64))
    centroids: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    part_map: np.ndarray | None = None


def _table(keys: np.ndarray, values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``keys`` increasing, each once, and the values of their last occurrences: the lookup
    table of ``dict(zip(keys, values))`` (for :func:`~mi_tspenv.tsp._strata_kernels.look_up`
    and :func:`~mi_tspenv.tsp._strata_kernels.part_seeds`); ``keys`` and ``values`` themselves
    when the keys already increase (the superpixels' labels always do)."""
    if keys.size < 2 or bool((keys[1:] > keys[:-1]).all()):
        return keys, values
    order = keys.argsort(kind="stable")
    k = keys[order]
    last = np.ones(k.size, bool)
    last[:-1] = k[1:] != k[:-1]
    return k[last], values[order[last]]


def previous_mean(state: StrataState, total: float, params: StrataParams) -> float | None:
    """``Gamma_a^{t-1}`` as this frame's tests use it: as stored, or (``relative_importance``)
    scaled by ``(total^t / total^{t-1})^a``, what a global change of brightness alone does to
    every importance, so that such a change merges or splits nothing."""
    if state.gamma_a is None or not params.relative_importance or not state.total:
        return state.gamma_a
    return state.gamma_a * (total / state.total) ** params.a


class _Cuts(NamedTuple):
    """Regions to cut (:func:`split_regions`), flat: cut ``q`` is of region ``regions[q]``.

    Attributes
    ----------
    regions
        ``(C,)`` int64 the regions to cut.
    n_parts
        ``(C,)`` int64 the parts each is cut into.
    seed_bounds
        ``(C + 1,)`` int64: cut ``q``'s seeds are ``seed_bounds[q]:seed_bounds[q + 1]`` of
        ``seed_ids`` and ``seeds`` (an empty range: none).
    seed_ids
        ``(S,)`` int64 the stratum id each seed's part takes.
    seeds
        ``(S, 3)`` directions the first parts of the region grow around: the tracked parts of
        the previous frame, moved with their superpixel.
    """

    regions: np.ndarray
    n_parts: np.ndarray
    seed_bounds: np.ndarray
    seed_ids: np.ndarray
    seeds: np.ndarray


#: ``seeds_of(regions) -> (seed_bounds, seed_ids, seeds)``: the tracked parts of the previous
#: frame that seed each region's cut, as :class:`_Cuts` has them (``build_strata``'s closure)
_SeedsOf = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass
class Strata:
    """The strata of one frame.

    Attributes
    ----------
    labels
        ``(H, W)`` int32 stratum index of each pixel.
    ids
        ``(N,)`` int64 persistent id of each stratum.
    mapped_regions, merged_regions
        ``(H, W)`` region index of each pixel right after the mapping from the previous frame
        (before this frame's merge-and-split) and after the first merge (before any split);
        :attr:`mapped_labels` and :attr:`merged_labels` number them ``0 ..`` when asked.
    merged, split
        ``(N,)`` bool: the stratum is a merged region / a part of a split region.
    stats
        Counts and importance figures.
    timings_ms
        Milliseconds of the mapping and of the merge-and-split.
    """

    labels: np.ndarray
    ids: np.ndarray
    mapped_regions: np.ndarray
    merged_regions: np.ndarray
    merged: np.ndarray
    split: np.ndarray
    stats: dict
    timings_ms: dict

    @cached_property
    def mapped_labels(self) -> np.ndarray:
        """``(H, W)`` int32 strata right after the mapping, for the paper's Figure 3."""
        return _compact(self.mapped_regions)

    @cached_property
    def merged_labels(self) -> np.ndarray:
        """``(H, W)`` int32 strata after the first merge (before any split), for Figure 2."""
        return _compact(self.merged_regions)


def contract_edges(adj: list[set[int]], i: int, j: int) -> None:
    """Merge node ``i`` of the symmetric adjacency ``adj`` into ``j``: ``i``'s neighbours become
    ``j``'s, ``i`` is left without edges and ``j`` without a loop."""
    for n in adj[i]:
        adj[n].discard(i)
        if n != j:
            adj[n].add(j)
            adj[j].add(n)
    adj[j].discard(i)
    adj[j].discard(j)
    adj[i] = set()


def _compact(regions: np.ndarray) -> np.ndarray:
    """Region indices renumbered ``0 ..`` in increasing order, int32."""
    return unique_inverse(regions)[1].reshape(regions.shape).astype(np.int32)


class _Regions:
    """Regions of one frame during merge-and-split: per-region sums and a pixel map."""

    def __init__(self, rl: np.ndarray, lum_pix: np.ndarray, sa_pix: np.ndarray, sp: np.ndarray,
                 params: StrataParams, mean_lum: float,
                 sums: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None) -> None:
        """``sums``: every region's integrated luminance, solid angle and pixel count, when
        already computed (what :meth:`recount` gives); else counted here."""
        self.rl = rl
        self.lum_pix, self.sa_pix = lum_pix, sa_pix
        self.p = params
        self.mean_lum = mean_lum
        n = int(rl.max()) + 1
        self.sp = sp.astype(np.int64)  # superpixel index of single-superpixel regions, else -1
        self.merged = np.zeros(n, bool)
        self.split = np.zeros(n, bool)
        self.alive = np.ones(n, bool)
        self.pid = np.full(n, -1, np.int64)
        # the regions cut into parts and each part's k-center generator, cut after cut
        self.gen: list[tuple[np.ndarray, np.ndarray]] = []
        # the superpixels of each merged region, in the order merged (a region that is not
        # merged is its one superpixel, sp); a merge replaces its region's list
        self.members: dict[int, list[int]] = {}
        self.spl = rl.copy()  # superpixel of every pixel
        if sums is None:
            self.recount()
        else:
            self.lum, self.sa, self.npix = sums

    # -- bookkeeping -------------------------------------------------------------------------

    def recount(self) -> None:
        """Recompute every region's integrated luminance, solid angle and pixel count."""
        region_sums = _superpixel_kernels().region_sums

        self.lum, self.sa, self.npix = region_sums(self.rl, self.lum_pix, self.sa_pix,
                                                   self.sp.size)

    def gamma(self, lum, sa):
        """Importance of Eq. 1."""
        return np.power(lum, self.p.a) * np.power(sa, self.p.b)

    def gammas(self) -> np.ndarray:
        """Importance of every live region (dead ones: nan)."""
        return np.where(self.alive, self.gamma(self.lum, self.sa), np.nan)

    def gamma_a(self, g: np.ndarray) -> float:
        """Mean importance of the live regions (Eq. 2): ``numpy.nanmean`` of ``g``, the regions'
        :meth:`gammas` as they are, its steps without its Python overhead (the same sum, of the
        array with zeros for the nans, over the same count)."""
        nan = np.isnan(g)
        n = g.size - int(np.count_nonzero(nan))
        if n == 0:
            return float(np.nanmean(g))  # nan, with numpy's warning
        return float(np.where(nan, 0.0, g).sum() / n)

    def intensity(self, r) -> np.ndarray:
        """Log mean intensity of regions, the quantity Eq. 5 compares."""
        return np.log1p(self.lum[r] / np.maximum(self.sa[r], 1e-300) / self.mean_lum)

    def neighbours(self, pairs: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Neighbours of every region, seam- and pole-aware, as lists
        (:func:`~mi_tspenv.tsp._strata_kernels.neighbour_lists`: region ``x``'s are
        ``nbrs[offs[x]:offs[x + 1]]``, increasing); ``pairs``: the
        :func:`~mi_tspenv.sphere.label_adjacency` of the region map, when known."""
        neighbour_lists = _kernels().neighbour_lists

        if pairs is None:
            h = int(np.sqrt(self.rl.size / 2))
            pairs = label_adjacency(self.rl.reshape(h, 2 * h))
        return neighbour_lists(pairs, self.sp.size)

    def adjacency(self) -> list[set[int]]:
        """Neighbour sets of every region, seam- and pole-aware. Each set is filled in
        increasing order, as ``set.add`` over the sorted pairs did (a set's order of iteration,
        which breaks ties of Eq. 4, depends on the order it was filled in)."""
        offs, nbrs = self.neighbours()
        flat = nbrs.tolist()
        return [set(flat[a:b]) for a, b in zip(offs[:-1].tolist(), offs[1:].tolist(),
                                               strict=True)]

    # -- operations --------------------------------------------------------------------------

    def join_members(self, i: int, j: int, sp: np.ndarray) -> None:
        """Region ``j``'s superpixels after region ``i`` merged into it: ``j``'s, then ``i``'s,
        in the order merged (``members``; a region never merged is its one superpixel of
        ``sp``, the superpixels as they were before the merge)."""
        m = self.members
        m[j] = (m.get(j) or [int(sp[j])]) + (m.get(i) or [int(sp[i])])

    def merge_into(self, i: int, j: int, adj: list[set[int]], redirect: np.ndarray) -> None:
        """Merge region ``i`` into region ``j`` (``j`` survives)."""
        self.lum[j] += self.lum[i]
        self.sa[j] += self.sa[i]
        self.npix[j] += self.npix[i]
        if self.pid[i] >= 0 and (self.pid[j] < 0 or self.sa[i] > self.sa[j] - self.sa[i]):
            self.pid[j] = self.pid[i]
        self.join_members(i, j, self.sp)
        self.sp[j] = -1
        self.merged[j] = True
        self.alive[i] = False
        redirect[i] = j
        contract_edges(adj, i, j)

    def best_partner(self, i: int, adj: list[set[int]], check_intensity: bool,
                     cap: float = np.inf) -> int:
        """Neighbour ``j*`` of Eq. 4 (subject to Eq. 5 when asked) among those the merge with
        which stays at or below ``cap``, or -1 when there is none."""
        cand = np.array([j for j in adj[i] if self.alive[j] and not self.split[j]], np.int64)
        if cand.size == 0:
            return -1
        if check_intensity:
            ok = np.abs(self.intensity(cand) - self.intensity(i)) < self.p.intensity_eps
            cand = cand[ok]
            if cand.size == 0:
                return -1
        g = self.gamma(self.lum[i] + self.lum[cand], self.sa[i] + self.sa[cand])
        if cap < np.inf:
            keep = g <= cap
            cand, g = cand[keep], g[keep]
            if cand.size == 0:
                return -1
        return int(cand[np.argmin(g)])

    def apply_redirect(self, redirect: np.ndarray) -> None:
        """Point every pixel at the region it was merged into
        (:func:`~mi_tspenv.tsp._strata_kernels.redirected`)."""
        redirected = _kernels().redirected

        self.rl = redirected(self.rl, redirect)


def merge_phase(reg: _Regions, threshold: float, min_live: int = 0,
                cap: float = np.inf) -> int:
    """Merging operation (Eqs. 3-5): returns the number of merges.

    Regions below the threshold are merged, least important first; a merged region still below
    it is merged again, until no region below it has a partner (so the operation is idempotent:
    an unchanged frame gives unchanged strata). A merge whose importance would exceed ``cap``
    is not a partner (``StrataParams.merge_cap``).

    The merges are made by :func:`~mi_tspenv.tsp._strata_kernels.merge_regions`; at a tie at
    Eq. 4's minimum, which the order of Python's neighbour sets breaks, the phase is made
    from the start by :func:`_merge_phase_sets`.
    """
    merge_regions = _kernels().merge_regions

    p = reg.p
    arrays = [reg.lum, reg.sa, reg.npix, reg.pid, reg.sp, reg.merged, reg.alive]
    redirect = np.arange(reg.sp.size)
    args = (threshold, 1.0 + p.decision_hysteresis, min_live, cap, float(p.a), float(p.b),
            float(p.intensity_eps), float(reg.mean_lum))
    none = np.empty(0, np.int64)
    sp = reg.sp  # the superpixels before the phase (its merges are made on copies)
    status, merges = merge_regions(none, none, *arrays, reg.split, redirect, *args)
    if status == 1:  # a region to merge: with the neighbours, on copies
        offs, nbrs = reg.neighbours()
        arrays = [x.copy() for x in arrays]
        status, merges = merge_regions(offs, nbrs, *arrays, reg.split, redirect, *args)
        if status == 2:
            return _merge_phase_sets(reg, threshold, min_live, cap)
        reg.lum, reg.sa, reg.npix, reg.pid, reg.sp, reg.merged, reg.alive = arrays
    for i, j in merges.tolist():
        reg.join_members(i, j, sp)
    if merges.size:
        reg.apply_redirect(redirect)
    return len(merges)


def _merge_phase_sets(reg: _Regions, threshold: float, min_live: int = 0,
                      cap: float = np.inf) -> int:
    """:func:`merge_phase` over Python neighbour sets (contracted as regions merge), whose
    order of iteration breaks ties of Eq. 4."""
    adj = None  # computed when first needed, from the regions before any merge
    redirect = np.arange(reg.sp.size)
    n = 0
    slack = 1.0 + reg.p.decision_hysteresis
    live = int(reg.alive.sum())
    while live > min_live:
        g = reg.gammas()
        # a region that kept its id must fall further below the threshold to be merged
        thr = np.where((reg.pid >= 0) & ~reg.merged, threshold / slack, threshold)
        below = (reg.alive & ~reg.split & (g < thr)).nonzero()[0]
        merged_now = 0
        for i in below[g[below].argsort(kind="stable")].tolist():
            if live <= min_live:
                break
            if not reg.alive[i] or not reg.gamma(reg.lum[i], reg.sa[i]) < thr[i]:
                continue
            if adj is None:
                adj = reg.adjacency()
            j = reg.best_partner(i, adj, check_intensity=True, cap=cap)
            if j < 0:
                continue
            reg.merge_into(i, j, adj, redirect)
            merged_now += 1
            live -= 1
        n += merged_now
        if merged_now == 0:
            break
    if n:
        reg.apply_redirect(redirect)
    return n


def split_regions(reg: _Regions, cuts: _Cuts, dirs: np.ndarray,
                  carried: np.ndarray | None = None, split_above: float = np.inf) -> np.ndarray:
    """Cut regions by Hochbaum-Shmoys k-center, one after the other
    (:func:`~mi_tspenv.tsp._strata_kernels.kcenter_cuts`,
    :func:`~mi_tspenv.tsp._strata_kernels.apply_cuts`; the new parts appended to the regions by
    :func:`~mi_tspenv.tsp._strata_kernels.append_parts`).

    ``cuts``: the regions and their parts (:class:`_Cuts`). The first parts of a region grow
    around its seeds and take their ids; the rest get ids later. With ``carried`` (the
    previous frame's part id of every pixel, carried by the flow:
    ``StrataParams.stable_recut``), a region's previous cut is kept instead when it can be
    (:func:`_carried_cut`) and none of its parts is more important than ``split_above`` (the
    split test's threshold) or than the fresh cut's most important part. Returns the pixels of
    the regions cut, in index order; connectivity is restored by the caller.
    """
    kernels = _kernels()
    append_parts = kernels.append_parts
    apply_cuts = kernels.apply_cuts
    kcenter_cuts = kernels.kcenter_cuts

    regions = cuts.regions
    pixels, pix_bounds, *cut_of, cut = kcenter_cuts(
        reg.rl, regions, cuts.n_parts, cuts.seeds, cuts.seed_bounds, cuts.seed_ids, dirs,
        reg.lum_pix, reg.p.weighted_split, reg.sp.size)
    if carried is not None:
        cut_of = _keep_carried_cuts(reg, cuts, pixels, pix_bounds, cut_of, carried, dirs,
                                    split_above)
    part_region, part_pid, part_gen, part_bounds = apply_cuts(
        reg.rl, regions, pixels, pix_bounds, *cut_of, dirs, reg.sp.size)
    reg.sp, reg.merged, reg.split, reg.alive, reg.pid = append_parts(
        reg.sp, reg.merged, reg.split, reg.alive, reg.pid, regions, part_pid, part_bounds)
    reg.gen.append((part_region, part_gen))
    return cut


def _keep_carried_cuts(reg: _Regions, cuts: _Cuts, pixels: np.ndarray,
                       pix_bounds: np.ndarray, cut_of: list[np.ndarray], carried: np.ndarray,
                       dirs: np.ndarray, split_above: float) -> list[np.ndarray]:
    """``stable_recut``: the cuts of :func:`~mi_tspenv.tsp._strata_kernels.kcenter_cuts`
    (``cut_of``: assignment, centres and their bounds, ids and their bounds), with the
    previous cut of each tracked region that keeps it (see :func:`split_regions`)."""
    assign, centers, center_bounds, ids, id_bounds = cut_of
    per_region = []
    sb = cuts.seed_bounds
    for q, n_parts in enumerate(cuts.n_parts.tolist()):
        pix = pixels[pix_bounds[q] : pix_bounds[q + 1]]
        fresh = (assign[pix_bounds[q] : pix_bounds[q + 1]],
                 centers[center_bounds[q] : center_bounds[q + 1]],
                 ids[id_bounds[q] : id_bounds[q + 1]])
        seed_ids = cuts.seed_ids[sb[q] : sb[q + 1]]
        if len(seed_ids) >= n_parts:
            kept = _carried_cut(pix, carried[pix], seed_ids[:n_parts],
                                cuts.seeds[sb[q] : sb[q] + n_parts], dirs)
            if kept is not None and (_max_part_gamma(reg, pix, kept[0])
                                     <= max(split_above, _max_part_gamma(reg, pix, fresh[0]))):
                fresh = (kept[0], kept[1], seed_ids[:n_parts])
        per_region.append(fresh)
    bounds = [np.zeros(cuts.regions.size + 1, np.int64) for _ in range(2)]
    for b, j in zip(bounds, (1, 2), strict=True):
        np.cumsum([len(r[j]) for r in per_region], out=b[1:])
    return [np.concatenate([r[0] for r in per_region]).astype(np.int64),
            np.concatenate([r[1] for r in per_region]).astype(np.int64), bounds[0],
            np.concatenate([r[2] for r in per_region]).astype(np.int64), bounds[1]]


def _carried_cut(pix: np.ndarray, carried: np.ndarray, ids: np.ndarray, gens: np.ndarray,
                 dirs: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """The previous frame's cut of a region into the parts ``ids`` (moved generators
    ``gens``), kept: each pixel of ``pix`` whose ``carried`` part id is one of ``ids`` stays
    in that part, the others go to the nearest generator. Returns ``(assign, centers)`` as
    :func:`~mi_tspenv.kcenter.kcenter_partition` does (part ``i`` is ``ids[i]``; a part's
    centre is its pixel nearest its generator). A part that kept no pixel (its pixels went to
    another superpixel) takes the pixel nearest its generator from a part of several pixels;
    None when there is no such pixel."""
    n = len(ids)
    if pix.size < n:
        return None
    order = ids.argsort(kind="stable")
    j, hit = find_sorted(ids[order], carried)
    assign = np.where(hit, order[j], -1)
    score = dirs[pix] @ np.asarray(gens).T
    if not hit.all():
        assign[~hit] = np.argmax(score[~hit], axis=1)
    count = np.bincount(assign, minlength=n)
    for i in (count == 0).nonzero()[0].tolist():
        donors = count[assign] > 1
        if not donors.any():
            return None
        p = int(np.argmax(np.where(donors, score[:, i], -np.inf)))
        count[assign[p]] -= 1
        assign[p] = i
        count[i] = 1
    score[assign[:, None] != np.arange(n)[None, :]] = -np.inf
    return assign.astype(np.int64), np.argmax(score, axis=0).astype(np.int64)


def _max_part_gamma(reg: _Regions, pix: np.ndarray, assign: np.ndarray) -> float:
    """Importance of the most important part of a cut of the pixels ``pix``."""
    lum = np.bincount(assign, reg.lum_pix[pix])
    sa = np.bincount(assign, reg.sa_pix[pix])
    return float(np.max(reg.gamma(lum, sa)))


def finish_splits(reg: _Regions, height: int, cut: np.ndarray) -> None:
    """Make every part connected (within its superpixel) and recount the regions.

    ``cut``: the pixels of the regions just split, in index order (every other region is
    connected).
    """
    enforce_connectivity(reg.rl, height, group=reg.spl, pixels=cut)
    reg.recount()
    reg.alive = reg.npix > 0


def split_phase(reg: _Regions, gamma_a: float, height: int, seeds_of: _SeedsOf,
                carried: np.ndarray | None, g: np.ndarray) -> int:
    """Splitting operation (Eqs. 6-7): returns the number of regions split.

    Every region with ``Gamma > beta Gamma_a`` that is not a merged region is cut into
    ``N = min(floor(Gamma / Gamma_a), M)`` parts; ``seeds_of(regions)`` gives, for each, the
    tracked generators (and ids) of the previous frame's parts that lie in it (``seed_bounds,
    seed_ids, seeds`` as :class:`_Cuts` has them); ``carried``: see :func:`split_regions`;
    ``g``: the regions' :meth:`_Regions.gammas` as they are. The regions and their counts are
    found by :func:`~mi_tspenv.tsp._strata_kernels.split_cuts`.
    """
    if not gamma_a > 0:
        return 0
    regions, n_parts = _kernels().split_cuts(g, reg.alive, reg.merged, reg.pid, reg.npix,
                                             reg.p.beta * gamma_a,
                                             1.0 + reg.p.decision_hysteresis, gamma_a)
    if regions.size:
        cuts = _Cuts(regions, n_parts, *seeds_of(regions))
        dirs = pixel_directions(height).reshape(-1, 3)
        finish_splits(reg, height, split_regions(reg, cuts, dirs, carried, reg.p.beta * gamma_a))
    return int(regions.size)


def cap_phase(reg: _Regions, max_lights: int) -> int:
    """Merge the least important regions (Eq. 4, no Eq. 5) until at most ``max_lights`` remain."""
    adj = reg.adjacency()
    redirect = np.arange(reg.sp.size)
    n = 0
    while int(reg.alive.sum()) > max(1, max_lights):
        g = reg.gammas()
        for i in np.argsort(g, kind="stable").tolist():
            if not reg.alive[i]:
                continue
            cand = [j for j in adj[i] if reg.alive[j]]
            if not cand:
                continue
            cand = np.array(cand)
            j = int(cand[np.argmin(reg.gamma(reg.lum[i] + reg.lum[cand],
                                             reg.sa[i] + reg.sa[cand]))])
            reg.split[j] = False
            reg.merge_into(i, j, adj, redirect)
            n += 1
            break
        else:
            break
    if n:
        reg.apply_redirect(redirect)
    return n


def build_strata(
    frame_lum: np.ndarray,
    sa_pix: np.ndarray,
    sp_labels: np.ndarray,
    sp_ids: np.ndarray,
    state: StrataState,
    params: StrataParams,
    new_id,
    relit: bool = False,
    flow: np.ndarray | None = None,
    adjacency: np.ndarray | None = None,
) -> tuple[Strata, StrataState]:
    """Strata of one frame from its superpixels and the previous frame's state.

    Parameters
    ----------
    frame_lum
        ``(P,)`` luminance of every pixel.
    sa_pix
        ``(P,)`` solid angle of every pixel.
    sp_labels
        ``(H, W)`` superpixel index of every pixel, ``0 .. K-1``.
    sp_ids
        ``(K,)`` persistent superpixel labels.
    state
        The previous frame's :class:`StrataState` (empty on the first frame).
    params
        :class:`StrataParams`.
    new_id
        ``new_id() -> int``: a stratum id never used before.
    relit
        The frame was relit abruptly (its superpixels were re-seeded in part): see
        ``StrataParams.relit_merge_base``.
    flow
        ``(H, W, 2)`` backward flow the superpixels were carried with from the previous frame
        (None: none, the pixels stay put); carries the previous cut for ``stable_recut``.
    adjacency
        :func:`~mi_tspenv.sphere.label_adjacency` of ``sp_labels``, when known
        (:attr:`Superpixels.adjacency <mi_tspenv.tsp.superpixels.Superpixels>`; None: computed
        here when needed).

    Returns
    -------
    strata : Strata
    state : StrataState
        For the next frame.
    """
    superpixel_sums = _kernels().superpixel_sums

    h, w = sp_labels.shape
    spl = sp_labels.ravel().astype(np.int64)
    k = sp_ids.size
    lum_pix = frame_lum * sa_pix
    lum_sum = lum_pix.sum()
    mean_lum = max(float(lum_sum / sa_pix.sum()), 1e-300)
    dirs = pixel_directions(h).reshape(-1, 3)
    # the superpixels' centroids and (for the regions) sums, in one pass
    centroids, sp_lum, sp_sa, sp_npix = superpixel_sums(spl, lum_pix, sa_pix, dirs, k)

    total = float(lum_sum)
    gamma_prev = previous_mean(state, total, params)
    reg = _Regions(spl, lum_pix, sa_pix, np.arange(k), params, mean_lum,
                   (sp_lum, sp_sa, sp_npix))  # spl is its own
    reg.pid[:] = _kernels().look_up(state.single_labels, state.single_ids, sp_ids, -1)
    t0 = time.perf_counter()
    # Eq. 1 of every region, computed again only after a step that changed the regions
    g = reg.gammas()
    n_mapped = (_map_groups(reg, state, gamma_prev, sp_ids, params, adjacency, g)
                if params.map_merged else 0)
    if n_mapped:
        g = reg.gammas()

    def seeds_of(r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Previous parts of the superpixel of each region of ``r``, moved with it
        (:func:`~mi_tspenv.tsp._strata_kernels.part_seeds`): ``seed_bounds, seed_ids, seeds``
        as :class:`_Cuts` has them, their ids and generators (or centroids), none for a region
        whose superpixel was not split.

        Only a whole superpixel is seeded: parts already cut on this frame are cut afresh."""
        if not params.track_splits or r.size == 0 or state.part_labels.size == 0:
            return np.zeros(r.size + 1, np.int64), np.empty(0, np.int64), np.empty((0, 3))
        return _kernels().part_seeds(r, reg.sp, reg.split, sp_ids, centroids, state.part_labels,
                                     state.part_bounds, state.part_ids, state.part_dirs,
                                     state.centroid_labels, state.centroids)

    carried = None
    if state.part_map is not None and state.part_map.size == spl.size:
        carried = state.part_map
        if flow is not None:
            from .flow import warp_labels

            carried = warp_labels(carried.reshape(h, w), flow).ravel()
    if params.track_splits and state.part_labels.size and gamma_prev:
        stats_parts = _map_parts(reg, gamma_prev, h, seeds_of, carried, g)
    else:
        stats_parts = 0
    if stats_parts:
        g = reg.gammas()

    mapped_labels = reg.rl.copy()
    t1 = time.perf_counter()

    stats = {"merges": 0, "splits": 0, "iterations": 0, "mapped": n_mapped,
             "groups_prev": state.group_ids.size, "mapped_splits": stats_parts}
    merged_labels = None
    split_floor = 0.0
    min_live = 0
    if params.max_count_drop is not None and state.n_strata:
        min_live = int(np.ceil((1.0 - params.max_count_drop) * state.n_strata))
    base_prev = gamma_prev
    if params.steady_merge and state.merge_base is not None:
        base_prev = state.merge_base * (gamma_prev / state.gamma_a if state.gamma_a else 1.0)
        if relit and params.relit_merge_base and not params.relative_importance and state.total:
            base_prev *= (total / state.total) ** params.a
    base = None
    gan = reg.gamma_a(g)
    for it in range(params.max_iter):
        ga = gan
        base = min(ga if base_prev is None else base_prev, ga)
        cap = params.beta * ga if params.merge_cap else np.inf
        n_merged = merge_phase(reg, params.alpha * base, min_live, cap)
        stats["merges"] += n_merged
        if merged_labels is None:
            merged_labels = reg.rl.copy()
        if n_merged:
            g = reg.gammas()
        ga_merged = reg.gamma_a(g) if n_merged else ga
        if it == 0:
            split_floor = ga_merged
        ga_split = max(ga_merged, split_floor) if params.steady_split else ga_merged
        n_split = split_phase(reg, ga_split, h, seeds_of, carried, g)
        stats["splits"] += n_split
        if n_split:
            g = reg.gammas()
        gan = reg.gamma_a(g) if n_split else ga_merged
        stats["iterations"] = it + 1
        if abs(ga - gan) <= params.epsilon * max(ga, 1e-300):
            break
    if params.max_lights is not None:
        stats["capped"] = cap_phase(reg, int(params.max_lights))
        if stats["capped"]:
            g = reg.gammas()

    t2 = time.perf_counter()
    live, labels = unique_inverse(reg.rl)
    ids = _unique_ids(reg.pid[live], reg.sa[live], new_id)
    g = g[live]  # (every region of the map is live)
    g_mean, g_std = _mean_std(g) if g.size else (0.0, 0.0)
    stats.update(
        n_strata=int(live.size),
        gamma_a=float(g_mean),
        gamma_cv=float(g_std / g_mean) if g.size and g_mean > 0 else 0.0,
    )
    strata = Strata(
        labels=labels.reshape(h, w).astype(np.int32),
        ids=ids,
        mapped_regions=mapped_labels.reshape(h, w),
        merged_regions=merged_labels.reshape(h, w),
        merged=reg.merged[live].copy(),
        split=reg.split[live].copy(),
        stats=stats,
        timings_ms={"mapping": (t1 - t0) * 1e3, "merge_split": (t2 - t1) * 1e3},
    )
    nxt = _next_state(reg, live, ids, labels, sp_ids, centroids, stats["gamma_a"])
    nxt.total, nxt.n_strata, nxt.merge_base = total, int(live.size), base
    return strata, nxt


def _map_parts(reg: _Regions, gamma_prev: float, height: int, seeds_of: _SeedsOf,
               carried: np.ndarray | None, g: np.ndarray) -> int:
    """Beyond the paper: cut again, around their moved generators, the superpixels that were
    split on the previous frame, and let the parts keep their ids.

    A superpixel whose importance still passes the split test against the previous frame's
    mean (``Gamma > beta Gamma_a^{t-1}``, the counterpart of Eq. 8 for merged regions) is cut
    into ``min(parts it had, floor(Gamma / Gamma_a^{t-1}), M)`` parts -- Eq. 7 against the
    previous mean, never more parts than before -- else it stays whole and the merge-and-split
    decides. Parts that grew too important are split further by the merge-and-split as usual.
    (Keeping every part for as long as the superpixel passes the test, without Eq. 7's cap,
    lets the count run away: parts are never merged, each part lowers ``Gamma_a``, and a
    lower ``Gamma_a`` passes more superpixels; a brightening sky went from 235 to 1,000 strata
    at 256x128 that way.) ``seeds_of``, ``carried``: see :func:`split_phase`; ``g``: the
    regions' :meth:`_Regions.gammas` as they are.
    """
    keep = reg.p.beta * gamma_prev / (1.0 + reg.p.decision_hysteresis)
    todo = (reg.alive & ~reg.merged & (g > keep)).nonzero()[0]
    seed_bounds, seed_ids, seeds = seeds_of(todo)
    count = seed_bounds[1:] - seed_bounds[:-1]  # 0: not split on the previous frame
    n_parts = np.minimum(np.minimum(count, np.floor(g[todo] / gamma_prev)),
                         reg.npix[todo]).astype(np.int64)
    cuts = _Cuts(*_kernels().select_cuts(todo, n_parts, seed_bounds, seed_ids, seeds,
                                         n_parts >= 2))
    if cuts.regions.size:
        dirs = pixel_directions(height).reshape(-1, 3)
        finish_splits(reg, height, split_regions(reg, cuts, dirs, carried, keep))
    return int(cuts.regions.size)


def _mean_std(g: np.ndarray) -> tuple[np.float64, np.float64]:
    """``g.mean()`` and ``g.std()`` of a non-empty float64 array, bit for bit: numpy's own
    steps (``numpy._core._methods._var``: the mean of the squared deviations from the mean,
    both by :func:`~.superpixels._mean`, then the root) without the Python around them."""
    mean = _mean(g)
    return mean, np.sqrt(_mean(np.square(g - mean)))


def _unique_ids(pid: np.ndarray, sa: np.ndarray, new_id) -> np.ndarray:
    """Final stratum ids: tracked ids kept (the largest stratum wins a contested id), new ones
    for the rest (:func:`~mi_tspenv.tsp._strata_kernels.contested_ids`), in stratum order."""
    ids = pid.copy()
    for i in _kernels().contested_ids(pid, sa).tolist():
        ids[i] = new_id()
    return ids


def _map_groups(reg: _Regions, state: StrataState, gamma_prev: float | None,
                sp_ids: np.ndarray, params: StrataParams,
                pairs: np.ndarray | None = None, g: np.ndarray | None = None) -> int:
    """Merge again, on this frame, the superpixels merged together on the previous frame.

    Each group, in the order of ``state.group_ids``, merges the largest connected set of its
    superpixels present on this frame that are candidates (Eq. 8, not merged yet), when of
    two or more (:func:`~mi_tspenv.tsp._strata_kernels.map_groups`). The adjacency is that of
    the superpixels before any merge: two candidates are never merged ones, and merging
    others changes no edge between them. ``pairs``: the label adjacency of the superpixels,
    when known; ``g``: :meth:`_Regions.gammas`, when already computed."""
    if state.group_ids.size == 0:
        return 0
    kernels = _kernels()
    largest_part = kernels.largest_part
    look_up = kernels.look_up
    map_groups = kernels.map_groups
    merge_part = kernels.merge_part

    offs, nbrs = reg.neighbours(pairs)
    redirect = np.arange(reg.sp.size)
    gamma_prev = gamma_prev if gamma_prev is not None else np.inf
    gids, bounds = state.group_ids, state.group_bounds
    order = sp_ids.argsort(kind="stable")
    # index on this frame
    members = look_up(sp_ids[order], order, state.group_labels.astype(np.int64), -1)
    # Eq. 8, for every region at once: a region's importance only changes when it takes in
    # another, and then it is merged and no longer a candidate
    whole = params.eq8_whole_set
    ok = reg.alive & ~reg.merged
    if whole:  # the set as a whole, tested with numpy's sums and powers, group by group
        mark = np.zeros(ok.size, np.int8)
        parts = []
        for q in range(gids.size):
            part = largest_part(offs, nbrs, members[bounds[q]:bounds[q + 1]], ok, mark)
            if part.size < 2 or not reg.gamma(reg.lum[part].sum(),
                                              reg.sa[part].sum()) <= gamma_prev:
                continue
            merge_part(part, reg.lum, reg.sa, reg.npix, reg.pid, reg.sp, reg.merged,
                       reg.alive, ok, redirect)
            reg.pid[part[0]] = gids[q]
            parts.append(part.tolist())
    else:
        ok &= (reg.gammas() if g is None else g) <= gamma_prev  # (dead: nan, not ok)
        flat, part_bounds = map_groups(offs, nbrs, members, bounds, gids, ok, reg.lum, reg.sa,
                                       reg.npix, reg.pid, reg.sp, reg.merged, reg.alive,
                                       redirect)
        flat, pb = flat.tolist(), part_bounds.tolist()
        parts = [flat[a:b] for a, b in zip(pb[:-1], pb[1:], strict=True)]
    for part in parts:
        reg.members[part[0]] = part
    if parts:
        reg.apply_redirect(redirect)
    return len(parts)


def _next_state(reg: _Regions, live: np.ndarray, ids: np.ndarray, labels: np.ndarray,
                sp_ids: np.ndarray, centroids: np.ndarray, gamma_a: float) -> StrataState:
    """What the final regions leave for the next frame (:class:`StrataState`, all but ``total``,
    ``n_strata`` and ``merge_base``, which the caller sets): ``live`` the regions of the map,
    ``ids`` and ``labels`` their stratum ids and the map in their numbering, ``sp_ids`` the
    persistent superpixel labels, ``centroids`` the superpixels' mean directions, ``gamma_a`` the
    final mean importance."""
    kernels = _kernels()
    last_generators = kernels.last_generators
    part_map = kernels.part_map
    parts_by_superpixel = kernels.parts_by_superpixel
    weighted_label_sums = kernels.weighted_label_sums

    n = live.size
    merged, split = reg.merged[live], reg.split[live]
    sp_of = sp_ids[reg.sp[live]]  # persistent superpixel of each (not merged) stratum
    groups = merged.nonzero()[0]
    members = [reg.members[r] for r in live[groups].tolist()]
    group_bounds = np.zeros(groups.size + 1, np.int64)
    np.cumsum(np.fromiter(map(len, members), np.int64, len(members)), out=group_bounds[1:])
    single = ~merged & ~split
    single_labels, single_ids = _table(sp_of[single], ids[single])
    centroid_labels, centroid_dirs = _table(sp_ids, centroids)
    state = StrataState(
        gamma_a=gamma_a, group_ids=ids[groups], group_bounds=group_bounds,
        group_labels=sp_ids[np.fromiter(chain.from_iterable(members), np.int64,
                                        int(group_bounds[-1]))],  # group after group
        single_labels=single_labels, single_ids=single_ids, centroid_labels=centroid_labels,
        centroids=centroid_dirs)
    if reg.p.stable_recut and reg.p.track_splits:
        state.part_map = part_map(labels, split, ids)
    # each part's generator (the last cut's of a region cut again), else its centroid
    regions, gens = np.empty(0, np.int64), np.empty((0, 3))
    if reg.p.steady_generators and reg.gen:
        regions, gens = last_generators(np.concatenate([r for r, _ in reg.gen]),
                                        np.concatenate([g for _, g in reg.gen]), live,
                                        reg.sp.size)
    no_gen = split & ~merged
    no_gen[regions] = False
    if no_gen.any():
        dirs = pixel_directions(int(np.sqrt(labels.size / 2))).reshape(-1, 3)
        pc = weighted_label_sums(labels, reg.sa_pix, dirs, n)
        pc /= np.maximum(np.linalg.norm(pc, axis=1, keepdims=True), 1e-300)
    else:
        pc = np.empty((n, 3))
    pc[regions] = gens
    # the split parts by superpixel, each superpixel's in stratum order
    state.part_bounds, state.part_labels, state.part_ids, state.part_dirs = (
        parts_by_superpixel(split, merged, sp_of, ids, pc))
    return state


def cut_spread(lum: np.ndarray, sa_pix: np.ndarray, labels: np.ndarray, ids: np.ndarray,
               factor: float, half_ids: dict[int, int], new_id: Callable[[], int],
               max_lights: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``StrataParams.spread_split``: the final strata with each stratum of wide spread cut in two.

    A stratum's spread is the second moment of its pixels' directions about its
    luminance-weighted mean direction ``m``, weighted by their power:
    ``S = sum_p Y_p dOmega_p |d_p - m|^2`` (what a point light at ``m`` leaves out of the
    stratum on a glossy lobe, to first order). Every stratum of at least two pixels with ``S``
    above ``factor`` times the mean of ``S`` over the frame's strata is cut through ``m``,
    across its principal axis (the eigenvector of largest eigenvalue of the same weighted
    second moment, signed so that its component of largest magnitude is positive); the pixels
    on the positive side become a new stratum, the rest keep the stratum's index and id. The
    new stratum's id is the one ``half_ids`` holds for the stratum's id (a stratum cut on
    consecutive frames gives its half the same id), else ``new_id()``, recorded there;
    ``half_ids`` keeps only this frame's cut strata. A cut that would leave a side empty is not
    made. With ``max_lights``, only the ``max_lights - N`` strata of largest spread (none when
    ``N >= max_lights``) are candidates. Only the lights are cut: the merge-and-split state of
    the next frame is the uncut strata's. The passes over the pixels are the kernels
    :func:`~mi_tspenv.tsp._strata_kernels.spread_sums`, ``spread_moments`` and ``spread_cut``
    (which also signs the axes); the eigenvectors are numpy's (``numpy.linalg.eigh``).

    Parameters
    ----------
    lum, sa_pix
        ``(P,)`` luminance and solid angle of every pixel.
    labels
        ``(H, W)`` stratum index of every pixel, ``0 .. N-1``.
    ids
        ``(N,)`` int64 persistent ids.
    factor
        The threshold on ``S`` relative to its mean over the strata (> 0).
    half_ids, new_id
        The ids of the new strata by the id of the stratum they were cut from (updated in
        place), and the source of ids never used before.
    max_lights
        Optional cap on the number of strata after the cuts.

    Returns
    -------
    labels, ids
        ``(H, W)`` int32 and ``(N + C,)`` int64: the strata after the ``C`` cuts, the new ones
        numbered ``N ..`` in the order of the strata they were cut from.
    """
    kernels = _kernels()
    lab = labels.ravel()
    n = int(ids.size)
    factors = direction_factors(labels.shape[0])
    mean, spread, npix = kernels.spread_sums(lab, lum, sa_pix, *factors, n)
    wide = (spread > factor * spread.mean()) & (npix >= 2)
    if max_lights is not None and int(wide.sum()) > max_lights - n:
        room = max(max_lights - n, 0)
        order = np.flatnonzero(wide)[np.argsort(-spread[wide], kind="stable")]
        wide[order[room:]] = False
    if not wide.any():
        half_ids.clear()
        return labels, ids
    moments, row_of = kernels.spread_moments(lab, lum, sa_pix, *factors, mean, wide)
    cut, ok = kernels.spread_cut(lab, *factors, mean, row_of, np.linalg.eigh(moments)[1], npix)
    parents = ids[wide][ok].tolist()
    kept = {p: half_ids[p] for p in parents if p in half_ids}
    half_ids.clear()
    half_ids.update(kept)
    extra = np.empty(len(parents), np.int64)
    for k, p in enumerate(parents):
        if p not in half_ids:
            half_ids[p] = new_id()
        extra[k] = half_ids[p]
    return cut.reshape(labels.shape), np.concatenate([ids, extra])
