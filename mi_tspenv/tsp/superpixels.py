"""Online temporal superpixels on the sphere: an equivalent of Chang et al.'s TSP for the method.

The paper needs from TSP only this: superpixels that follow the same part of the scene from
frame to frame and keep their labels. We build that online from two frames at a time:

1. **First frame.** Centres on a Fibonacci sphere (near-uniform in solid angle, so superpixels
   near the poles are not slivers); every pixel joins its nearest centre; SLIC-style refinement.
2. **Next frames.** The previous label map is carried to the current frame along a dense,
   seam-aware backward optical flow (:mod:`.flow`), so every superpixel keeps its label where
   its content went; a few refinement iterations on the current frame snap it to the edges.
3. **Refinement** (SLIC on the sphere). The distance of a pixel to a superpixel is
   ``|f_p - f_k|^2 / m_k^2 + |x_p - x_k|^2 / S^2`` with ``m_k`` the compactness (by default
   higher where the map is dim: ``SuperpixelParams.smooth_compactness``), ``x`` the unit
   direction, ``f`` the colour in a log space (``log(1 + rgb / mean luminance)``, so highlights
   separate from their surroundings whatever the dynamic range) and ``S = sqrt(4 pi / K)`` the
   expected spacing.
   Only boundary pixels can change label, and only to the label of one of their 4 neighbours on
   the sphere (the seam and the poles included), which keeps the update local and fast.
4. **Births and deaths.** A superpixel grown beyond ``birth_fraction`` of the target solid
   angle (where the flow stretched it or left a gap) is split in two, and one that holds two
   intensity levels (a light appeared inside it: the refinement moves pixels only between
   neighbouring superpixels, so it cannot carve a new one out) is cut at the middle level; the
   new part is born with a new label. One shrunk below ``death_fraction`` is retired (its
   pixels go to its neighbours) unless it stands out from them: a small bright light keeps
   its own superpixel. Labels are never reused.
5. **Connectivity.** Every superpixel is one connected region on the sphere: stray fragments
   are handed to the neighbouring superpixels.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cache

import numpy as np

from ..sphere import (
    connected_components,
    find_sorted,
    flat_solid_angles,
    label_adjacency,
    luminance,
    neighbour_indices,
    pixel_directions,
    unique_inverse,
)
from .flow import (
    FLOW_ROWS,
    RESIDUAL_LEVELS,
    backward_flow,
    flow_checks,
    flow_difference,
    log_level,
    still_pair,
    tone_map_pair,
    warp_labels,
)


@cache
def _kernels():
    """:mod:`._superpixel_kernels`, imported on the first call (numba loads lazily) and kept:
    an import statement in each function that uses a kernel cost 2-4 us a call, tens of calls
    a frame."""
    from . import _superpixel_kernels

    return _superpixel_kernels


#: ``SuperpixelParams.smooth_rule``'s rules: what gives a superpixel the ``compactness`` of its
#: own (``span``), of a lamp (``bright``).
SMOOTH_RULES = ("span", "bright")


@dataclass
class SuperpixelParams:
    """Parameters of the temporal superpixels.

    Attributes
    ----------
    n_superpixels
        Target number of superpixels ``K`` (each about ``4 pi / K`` steradians).
    compactness
        ``m`` of the SLIC distance: larger means rounder, less colour-driven superpixels. It also
        moves ``hysteresis_contrast``'s threshold, a colour term divided by ``m^2``: scale that by
        ``(0.5 / m)^2`` to keep its threshold on ``|f_p - f_k|^2`` (2 with 10, 16 times the
        threshold, leaves tracked boundaries behind content that moved, and the births cutting mixed
        superpixels multiply: ``room`` 128x64, frames 1-29, 2 -> 124, CPU +8-12 % a frame). Measured
        and left at 0.5: 2 with ``hysteresis_contrast`` 0.625 in the rendered coherence study
        (``python scripts/coherence_study.py --data ../shared/data --tsp-params
        compactness=2,hysteresis_contrast=0.625``) met 52 of 54 targets (both ``hall`` 2 deg E(t) /
        mean too) and lowered tsp's E(t) against one light per pixel on ``hall`` (-19 to -34 %),
        ``room`` (-24 %), ``sun`` (-16 %) and ``sunsky`` (-7 %), but raised it on ``flame`` (+24 %)
        and ``museum`` (+10 to +13 %; RMSE +22 % at 2 deg, with 4-11 % fewer lights); 1 and 1.5, the
        threshold scaled the same way, raise those two too (E(t) of ``flame`` and ``museum`` 2 deg:
        +25 % and +28 % at 1, +15 % and +10 % at 1.5).
    smooth_compactness
        Flicker remedy: the compactness where the content is dim (None: ``compactness``
        everywhere, as in ``preset="paper"``). Each superpixel ``k`` gets its own ``m_k`` for the
        refinement of the frame from the share ``t_k`` in ``[0, 1]`` of ``smooth_rule`` (the
        labels carried onto the frame): ``1 / m_k^2`` goes linearly from
        ``1 / smooth_compactness^2`` at ``t_k = 0`` to ``1 / compactness^2`` at ``t_k = 1``. With
        the defaults (``bright`` with ``smooth_neighbours``) a superpixel that has, or touches one
        that has, a pixel of ``q = log(1 + Y / mean Y) >= smooth_level`` keeps ``compactness``
        and its colour-driven shape (a lamp, a window and their surroundings); one whose
        neighbourhood stays at or below half of it is refined with ``smooth_compactness`` and is
        rounder, so its boundaries follow the flow rather than faint texture.
        ``hysteresis_contrast`` keeps its threshold on ``|f_p - f_k|^2`` (that of
        ``compactness``), whatever ``m_k``. Measured against it off, in the rendered coherence
        study over three turns of the map (``python scripts/coherence_study.py --data
        ../shared/data --shift-columns=-1,0,1 --cases ...``, with and without ``--tsp-params
        '{"smooth_compactness": null}'``): the 72 targets of ``museum`` at 0.5 and 2 degrees,
        ``hall`` at 2 degrees and ``room`` all met (off: 67), and tsp's E(t) / RMSE against one
        light per pixel, means over the turns: ``room`` -13.8 % / -11.8 %, ``hall`` 2 deg
        -4.1 % / -3.4 %, 0.5 deg -5.1 % / -1.2 %, ``switch`` -1.6 % / -8.7 %, ``museum`` 2 deg
        -0.2 % / +0.5 %, 0.5 deg +0.9 % / -10.4 %, ``flame`` +1.7 % / -0.8 %, ``sunsky``
        unchanged, ``sun`` +6.9 % / +2.6 % (lights -1.4 to +3.2 %; every target of ``hall``
        0.5 deg, ``switch``, ``flame`` and ``sun`` met at every turn either way, ``sunsky``'s
        two RMSE targets at none either way; held out, ``--turntable-degrees 1 --cases
        museum-1deg,hall-1deg``: 36 of 36 either way, ``hall`` -2.8 % / -2.6 %, ``museum``
        +1.6 % / -6.3 %). Compactness 2 everywhere (with
        ``hysteresis_contrast`` 0.625, the same threshold) gains more on ``hall`` but costs
        ``museum`` 4-15 % of its lights (its tracked count climbs less over the frames) and
        raises its RMSE where the windows' lights sit; the ``span`` rule (``smooth_span`` 1:
        the span of ``q`` over the superpixel and its neighbours) raised ``room``'s and
        ``museum`` 2 deg's RMSE by 10-14 %. With an empty numba cache the first frame with it
        on compiles ``refine``'s signature with a weight per label (3.6 s of CPU) and
        :func:`~._superpixel_kernels.colour_weights` (2.0 s);
        :func:`~mi_tspenv.studies.bench.warm_up` loads both.
    smooth_span
        With ``smooth_compactness`` and ``smooth_rule`` ``span``: the span of log intensity
        from which a superpixel has ``compactness``.
    smooth_rule
        With ``smooth_compactness``: what gives a superpixel ``compactness`` (``t_k = 1``).
        ``bright`` (default): its brightest pixel's ``q`` (the labels carried onto the frame),
        ``t_k = 2 q / smooth_level - 1`` clipped to ``[0, 1]``. ``span``: the span of ``q``
        over it and its neighbours, ``t_k = span / smooth_span`` clipped to 1.
    smooth_level
        With ``smooth_rule`` ``bright``: the level of ``q`` from which a superpixel has
        ``compactness`` (half of it and below: ``smooth_compactness``).
    smooth_neighbours
        With ``smooth_rule`` ``bright``: a superpixel takes the largest ``t_k`` of itself and
        its neighbours, so the superpixels around a lamp weigh colour as it does. Without, they
        weigh it ``(smooth_compactness / compactness)^2`` times less and take the lamp's edge
        pixels (the test's disc: 4 of them), and ``hall``'s gain is lost (there too the rounder
        superpixels act at the bright ones).
    n_iter_first, n_iter
        Refinement iterations on the first frame and on every later frame.
    hysteresis
        A pixel changes superpixel only when that reduces its distance by this fraction, so
        the refinement settles instead of flipping pixels between neighbours.
    track_hysteresis
        Flicker remedy: the hysteresis of the refinement on every frame after the first (None:
        ``hysteresis``). Carried by the flow, a superpixel already fits its content; a higher
        value keeps its boundary pixels from flipping to a neighbour on a small change, which
        would move power and direction between the lights on either side. 1.5 by default
        (with ``hysteresis_contrast`` 10: a boundary pixel moves only where the content under
        it changed; see there). Alone (``hysteresis_contrast`` at 1) a higher value does
        little on a turning map (``museum.exr`` 0.5 deg, probe E(t): 0.00182 at 0.3, 0.00174
        at 0.6, 0.00180 at 1.5), and 0.5 then let the superpixel of the ``sun`` stress
        sequence lag behind the sun (E(t) and RMSE up by 60-70 %, before
        ``hysteresis_contrast``).
    hysteresis_contrast
        Flicker remedy (with ``track_hysteresis``): a boundary pixel whose colour term to its
        own superpixel, ``|f_p - f_k|^2 / m^2``, exceeds this no longer looks like it (the
        content under it changed: a light moved in or out) and changes superpixel with the
        first frame's ``hysteresis`` instead of ``track_hysteresis``, so a superpixel follows
        a moving light without lagging while still boundaries stay still. None: off. 10 by
        default, with ``track_hysteresis`` 1.5 (was 1 and 0.3): on a map turning slowly every
        boundary pixel's content changes a little each frame, and with a threshold of 1 the
        refinement moved boundaries (power and direction between neighbouring lights) on every
        frame where one light per pixel only cross-fades. Probe E(t) / RMSE, 128x64, 30
        frames (``python scripts/flicker.py --runs tsp,q2tree,q2tree-const,sts,sts-const``),
        from (1, 0.3) to (10, 1.5): ``museum.exr`` 0.5 deg 0.00182 / 0.00444 -> 0.00114 /
        0.00388, ``hall.hdr`` 0.5 deg 0.00185 / 0.00515 -> 0.00118 / 0.00514, ``room``
        0.00502 / 0.0134 -> 0.00381 / 0.0151 (254 lights, was 299), ``flame`` 0.00071 ->
        0.00052, ``switch`` 0.00713 -> 0.00689, ``museum`` 2 deg 0.00292 -> 0.00276; worse on
        ``sunsky`` 0.00599 / 0.0065 -> 0.00697 / 0.0083, ``sun`` 0.00170 / 0.0061 -> 0.00186
        / 0.0064 and ``hall`` 2 deg 0.00384 -> 0.00390 (each still below the best baseline on
        ``sunsky`` and ``sun``). (5, 1.5): ``museum`` 0.5 deg 0.00128, ``room`` 0.00422. No
        boundary move at all (``n_iter=0``; None with 1.5 gave the same on ``museum``):
        ``museum`` 0.5 deg 0.00113, ``sun`` 0.00228, ``sunsky`` 0.00701, ``museum`` 2 deg
        0.00296. The rendered study (``python scripts/coherence_study.py``) needs
        ``StrataParams.merge_cap`` with it: without, on ``room`` two frames after the floor
        lamp switched on the superpixel holding the lamp was merged with a neighbour, one
        stratum of 12 pixels with 42 times the mean importance that as a merged stratum was
        never split (that frame's RMSE 0.72), and E(t) against one light per pixel rose from
        0.0148 to 0.0411; with it 0.0107 (RMSE 0.065 -> 0.055).
    subpixel_flow
        Flicker remedy: labels are carried by the flow to the nearest pixel, and the part of
        the displacement the rounding left out is carried over to the next frame, so content
        moving a fraction of a pixel a frame moves its superpixels by a pixel every few
        frames, as far as it moved (without it, a motion below half a pixel a frame never
        moves the labels, and one of 0.7 pixel moves them a whole pixel every frame). On by
        default with ``subpixel_flow_min`` 0.6.
    subpixel_flow_min
        With ``subpixel_flow``: the left-out part is carried over only where the flow of the
        frame is at least this long (pixels); elsewhere the labels round as without it, so
        content moving slowly stays under still labels (as one light per pixel cross-fades)
        and flow noise does not add up into moves. Probe E(t) / RMSE, 128x64, 30 frames
        (``python scripts/flicker.py --runs tsp,q2tree,q2tree-const,sts,sts-const``), from
        ``subpixel_flow`` off (with ``hysteresis_contrast`` 10): ``museum.exr`` 2 deg 0.00276 /
        0.00410 -> 0.00245 / 0.00386, ``hall.hdr`` 2 deg 0.00390 / 0.00522 -> 0.00341 /
        0.00520, ``sunsky`` 0.00697 / 0.0083 -> 0.00690 / 0.0076, ``sun`` 0.00186 -> 0.00182,
        the 0.5 deg turns unchanged, ``room`` 0.00381 -> 0.00384, ``switch`` 0.00689 ->
        0.00697. At 0 (carried everywhere): ``room`` 0.00612, ``museum`` 0.5 deg 0.00139,
        ``hall`` 0.5 deg 0.00158; at 0.4: ``room`` 0.00406, ``flame`` 0.00060 (0.00052 at 0.6).
    death_fraction, birth_fraction
        Retire below, split above these multiples of the target solid angle.
    birth_contrast
        A superpixel whose log intensity ``log(1 + Y / mean Y)`` spans more than this is cut in
        two at the middle level (a light appeared in it); one that differs from its
        surroundings by more than half of it is never retired.
    flow_preset
        OpenCV DIS preset: ``ultrafast``, ``fast`` or ``medium``. ``fast`` would meet issue
        12's 128x64 cost target (tsp's CPU per frame 0.70-0.76 of ``medium``'s at 128x64,
        ``python scripts/bench.py --resolutions 128x64 --methods tsp,q2tree --memory none
        --no-render --flow-rows-change off --tsp-variant flow_preset=fast``), but over three
        turns of the map on the coherence study's nine cases (``python
        scripts/coherence_study.py --data ../shared/data --shift-columns=-1,0,1 --tsp-params
        flow_preset=fast``, its tsp and baseline rows, Dec 24 17:38-17:58 UTC) it meets 148
        of the 162 targets against ``medium``'s 156: E(t) against one light per pixel +40 % on
        ``room`` (0.00408 -> 0.00572), +19 % on ``switch``, +13 % on ``sun``, +10 % on
        ``sunsky`` (whose RMSE falls 30 %, met at 2 of 3 turns), within 4.2 % elsewhere. At the
        map's own turn alone ``room`` was 3 % better: a single run is a lottery.
        ``ultrafast`` (0.66-0.70 of ``medium``'s CPU per frame at 128x64) meets 137 of the 162
        the same way (Dec 24 18:12-18:33 UTC): ``room``'s E(t) +110 % (0.00408 -> 0.00858),
        ``sun``'s +51 %, ``museum`` 2 deg's RMSE +11 %.
    flow_rows
        The flow's finest level has about this many rows at most (None: the preset's own at
        every resolution); see :func:`~mi_tspenv.tsp.flow.backward_flow`. 32 by default (was
        64): the 256x128 working frames get the 32-row flow the 128x64 frames already had
        (those unchanged); tsp / q2-tree at 256x128 in CPU time (``python scripts/bench.py
        --resolutions 256x128 --methods tsp,q2tree --no-render``) flame 4.9-5.4 -> 3.9-4.1,
        room 3.8-3.9 -> 3.0-3.1, sunsky 3.0-3.1 -> 2.4-2.5. Probe at 256x128, 30
        frames (the flicker study's cases, 64 -> 32), E(t): ``room`` 0.00641 -> 0.00625,
        ``sunsky`` 0.00698 -> 0.00671 (RMSE 0.0086 -> 0.0076), ``switch`` 0.00672 -> 0.00663,
        ``museum.exr`` / ``hall.hdr`` 0.5 and 2 deg within 1.5 %, ``flame`` 0.00015 ->
        0.00018 (baselines 0.00048+), ``sun`` 0.00139 -> 0.00143 (RMSE 0.0058 -> 0.0064;
        baselines 0.0052 / 0.0140) (``python scripts/flicker.py --env-res 256x128 --runs
        tsp,q2tree,sts``). Rendered (``python scripts/coherence_study.py --env-res 256x128
        --cases room-reading_room,sunsky-spheres,flame-grace_flame``), against one light per
        pixel, E(t) / RMSE: ``room`` 0.0178 / 0.0764 -> 0.0139 / 0.0691, ``sunsky`` 0.0103
        / 0.0355 -> 0.0084 / 0.0300, ``flame`` 0.00049 / 0.0024 -> 0.00053 / 0.0026.
    flow_refinement, flow_stride, flow_descent
        Off by default (None: the preset's, ``medium``'s 5, 3 and 25), measured and left off.
        DIS's variational refinement iterations per level, patch stride and gradient descent
        iterations per patch (see :func:`~mi_tspenv.tsp.flow.backward_flow`): a cheaper flow
        at the preset's finest level, which ``fast`` and ``ultrafast`` coarsen. Tried for
        issue 12's 128x64 cost target (tsp's time per frame at most 3 times q2-tree's;
        ``flame`` 3.3-3.5 in the same runs). tsp's time over the default's on the same frames,
        ``flame`` / ``room`` / ``sunsky`` (``python scripts/bench.py --resolutions 128x64
        --methods tsp,q2tree --no-render --memory none --flow-rows-change off --sequences
        flame,room,sunsky --tsp-variant ...``, Dec 24 21:38-22:18 UTC): refinement 0, stride 4
        and ``flow_pad`` 1/16 0.787 / 0.787 / 0.768 (``flame`` about 2.6 times q2-tree's);
        refinement 0 alone 0.826 / 0.853 / 0.849; refinement 1, stride 4, pad 1/16 0.846 /
        0.875 / 0.826; refinement 3 0.938 / 0.973 / 0.952; descent 12 0.968 / 0.980 / 0.960.
        Every one that saves enough loses coherence targets: the refinement smooths the flow on
        smooth skies and bright sources, where the flow gate and the labels' tracking depend
        on it. Rendered (``python scripts/coherence_study.py --data ../shared/data
        --shift-columns=-1,0,1 --cases room-reading_room,sunsky-reading_room,sun-spheres,
        sunsky-spheres --tsp-params '{"flow_refinement": 0, "flow_stride": 4, "flow_pad":
        0.0625}'``, its tsp and baseline rows, Dec 24 22:17-22:21 UTC): 57 of those four
        cases' 72 targets against the default's 66; ``room``'s E(t) against one light per
        pixel 0.00408 -> 0.00629 (STS 0.00579), its RMSE +54 %, against ``envmap`` +31-32 %
        (9 of 18 targets, the default 18); ``sunsky-reading_room``'s E(t) +37 % (16 of 18);
        ``sun``'s +69 % (still met); only ``sunsky-spheres`` gains (RMSE against one light per
        pixel 0.02959 -> 0.02147, met at 2 of 3 turns, its E(t) +26 %). The milder settings
        (refinement 3, descent 12) lose less and save 3-6 % (a screen of the study's
        renders against one light per pixel over lattices 290, 300, 310 outside the
        repository).
    flow_pad
        Off by default (None: an eighth of the width, 16 columns at 128x64), measured and left
        off. Seam padding of the flow's images, a fraction of the width; see
        :func:`~mi_tspenv.tsp.flow.backward_flow`. 1/16 (8 columns at 128x64): tsp's time 0.971
        / 0.980 / 0.971 of the default's on ``flame`` / ``room`` / ``sunsky`` (the ``bench.py``
        command above), but a flow change near the seam alone moves ``room``'s E(t) (a lottery
        there, not a saving worth taking).
    flow_still
        1/512 by default (was None: off; the paper preset keeps it off, a flow on every
        frame). No flow on still frames: where at most this fraction of the pixels of
        :func:`~.flow.tone_map_pair`'s images of the two frames differ by more than
        ``flow_still_levels`` (of 255) and none by more than ``flow_still_max``
        (:func:`~.flow.still_pair`), the flow is taken as zero and DIS is not run. On such a
        pair DIS finds sub-pixel noise: on ``flame``, whose flame flickers, at most 27 of the 8192
        pixels of the 128x64 frames differ by more than 16 levels, none by more than 85, and
        the flow is 0.1-0.7 pixels long, which moves no label or one by a pixel. Motion
        exceeds it on every moving case of the coherence study: a moving sun (sun and sky:
        195-237 levels), the 2-degree turntables (249-616 pixels beyond 16 levels), a lamp
        switching on (498 pixels, 240 levels); ``room``, which turns 0.75 degree a frame, has
        32-59 pixels beyond 16 levels on its quiet pairs. 1/512 is 16 pixels at 128x64, half
        of ``room``'s fewest: tsp takes 0.65 / 0.82 / 0.89 of its time without it on
        ``flame`` at 128x64 / 256x128 / 512x256, and ``room`` and ``sunsky``, which have no
        still pair, as before (``python scripts/bench.py --resolutions 128x64,256x128,512x256
        --methods tsp,q2tree --no-render --memory none --flow-rows-change off --sequences
        flame,room,sunsky --tsp-variant '{"flow_still": null}'``, Dec 25 00:44 UTC); tsp over
        q2-tree on the same frames on ``flame`` at 128x64 2.2-2.55 with it, 3.61 without it
        on Dec 24 (issue 12's target is 3). Rendered (``python
        scripts/coherence_study.py --data ../shared/data``, Dec 25, against the study of Dec 24
        without it): 70 of 72 targets, as without it, every value the same but ``flame``'s two
        cases' E(t), 0.2-1.4 % lower. Over lattices 290, 300 and 310 and three turns
        (``--cases flame-grace_flame,flame-spheres,hall-0.5deg --lattices 290,300,310
        --shift-columns=-1,0,1``) the three cases with still pairs meet 153 of their 162
        targets, each one as without it (``hall.hdr``'s values the same, ``flame``'s E(t) -1.4
        to +0.03 %, RMSE -0.1 to +0.5 %); the other cases never skip a flow (whether a pair
        is skipped depends on its frames alone). The frames whose flow was skipped:
        ``stats["flow_still"]`` (at 1/512, 22 of ``flame``'s 23 pairs at 128x64 and at 512x256
        (its 256x128 working frames), none of ``room``'s or ``sunsky``'s: ``python
        scripts/sample_seq.py --sequence SEQ --env-res RES --n-frames 24 --out DIR``, the
        per-frame reports' stats). A pixel-difference test cannot tell a turn of
        smooth content from a still frame: a smooth sky (``sunsky``'s sky without its sun)
        turning 4 degrees a frame at 128x64 (1.4 pixels) is skipped on every pair, so its
        strata stay where they are instead of following the sky, which on such content lowers
        E(t) on the flicker probe more than tenfold and raises the RMSE by under 5 %
        (``tests/test_tsp.py::test_flow_still_on_a_turning_smooth_sky``). Against tsp without
        it, 1/256 (32 pixels) skips ``room``'s quietest pairs too, which the rendered coherence
        study did not see (Dec 24: 210 of 216 targets over three turns, as without it; at
        lattices 290 and 310 on the five cases with still pairs 75 and 87 of 90, as without
        it) but the flicker probe does (Dec 25: ``room``'s E(t) 0.00336 -> 0.00341, above
        ``sts-const``'s 0.003403: ``python scripts/flicker.py --data ../shared/data
        --tsp-params flow_still=0.00390625``); 1/128 (64 pixels; Dec 24): tsp 0.62 / 0.66 /
        0.98 of its time on
        ``flame`` / ``room`` / ``sunsky`` but ``room-reading_room`` 0.4-4.5 % worse at every
        lattice, 594 of 648 targets over lattices 290, 300 and 310 and three turns
        (``python scripts/coherence_study.py --data ../shared/data --shift-columns=-1,0,1
        --lattices 290,300,310 --tsp-params flow_still=0.0078125``) against 597 without it.
    flow_still_levels, flow_still_max
        With ``flow_still``: the tone-mapped levels beyond which a pixel counts as changed, and
        the largest change of a still pair; 16 and 128 by default.
    reseed_threshold
        Re-seed (forget the previous frame, as on the first frame) when more than this
        fraction of the sphere is not explained by the flow
        (:func:`~mi_tspenv.tsp.flow.flow_residual`): after a scene cut or a motion the flow
        could not follow. Above 1: never.
    reseed_local
        Flicker remedy: when the residual is above ``reseed_threshold`` but at most
        ``reseed_all``, only the superpixels more than this fraction of whose solid angle
        (where the flow carried them) the flow does not explain are seeded afresh, with new
        labels; the others keep theirs (a lamp switching on changes part of the sphere, not
        all of it). None: every re-seed is of the whole sphere. 0.5 by default (probe,
        ``switch`` 128x64: E(t) 0.00743 -> 0.00517, RMSE 0.0085 -> 0.0062, global re-seeds 9
        -> 4 of 15 frames; ``cut`` and ``pan_fast`` still re-seed everything, unchanged).
    reseed_all
        With ``reseed_local``: above this residual the whole sphere is re-seeded (a cut).
    flow_gate
        Flicker remedy: the labels follow the frame's flow vectors of at least
        ``flow_gate_min`` pixels only when, over the pixels they move, they explain at least
        this fraction of the frame's change: the sum of ``|cur - prev|`` on
        :func:`~.flow.tone_map_pair`'s images falls by that fraction when ``prev`` is pulled
        along the flow (:func:`~.flow.flow_difference`). Otherwise those vectors are zero (and
        nothing of them is carried over by ``subpixel_flow``): the superpixels stay where they
        were and the refinement alone moves their boundaries. On a smooth sky whose brightness
        follows the sun (``sunsky``) DIS finds 2-12 pixels of flow a frame where nothing moved,
        and the superpixels -- with their lights -- slid across the sky: 30 % of the power in
        kept lights moved more than 5 degrees a frame, rendered E(t) against one light per pixel
        3.7 times STS's. Explained there: 7-33 % of the change (one frame 95 %); a map turning 6
        degrees a frame (2.1 pixels at 128x64): 90-93 %. 0.5 by default; None: the labels follow
        every flow. Rendered (``coherence_study``, 128x64, 24 frames, texel lights) ``sunsky``
        against one light per pixel: E(t) 0.0082 -> 0.0014 (STS 0.0024), RMSE 0.028 -> 0.030
        (STS 0.022); unchanged
        where every flow is shorter than ``flow_gate_min`` (the turntables at 0.5 and 2 degrees,
        ``flame``).
    flow_gate_min
        With ``flow_gate``: the length (pixels) from which a flow vector is gated; shorter ones
        move the labels by at most one pixel, through ``subpixel_flow``'s carry, and are always
        followed.
    reseed_sign
        With ``reseed_local``: the re-seed is local only when the mismatch of the superpixels
        to re-seed is one-signed, ``sum_k |sum d| / sum_k sum |d| >= reseed_sign`` (``d``: the
        current tone-mapped image minus the previous one along the flow, over each one's
        mismatched pixels): light switched on or off brightens or darkens a region, where
        content the flow lost (a sudden turn) leaves mismatches of both signs (measured:
        ``switch`` 1.00 at 64x32 .. 256x128, ``pan_fast``'s jump 0.62-0.88).
    horizon_density
        Off by default (None), measured and left off. ``c > 0``: the superpixels are laid out
        -- seeded, refined, born and retired -- on a sphere whose up coordinate is warped
        (:func:`horizon_warp_y`, :func:`horizon_geometry`) so that there are
        ``1 + (c - 1) exp(-el^2 / (2 band^2))`` times as many per steradian at elevation ``el``
        (normalised: the count stays ``n_superpixels``), ``c`` times more at the horizon than
        far from it; the strata and the lights use the true solid angles. Near the horizon the
        superpixels are shorter in elevation, not narrower (only ``y`` is warped). A scene
        prior: where a stratum's one light stands for an area the scene sees unevenly -- a
        visibility edge, a glossy lobe magnifying part of it -- its error grows with its
        power, and a floor puts such edges at or just below the horizon. Why it was tried: on
        the coherence study's ``sunsky-spheres`` (its only missed targets) most of tsp's
        squared error against one light per pixel sits on the rough-plastic sphere, under one
        uniform ground superpixel just below the horizon, over the place where that sphere
        shows the floor's edge; a column turn does not move it (on a uniform area the
        superpixels stay where the seed lattice put them), and q2-tree's and STS's octahedral
        leaves are smaller within a few degrees of the horizon than below it, where tsp's are
        of one size everywhere (a diagnosis of Dec 24 with scripts outside the repository;
        ``StrataParams.spread_split`` and ``b`` tried the same loss before). Rendered (``python
        scripts/coherence_study.py --cases sunsky-spheres --shift-columns=-1,0,1 --tsp-params
        horizon_density=1.7``, Dec 24 19:35 UTC): RMSE against one light per pixel 0.02958 ->
        0.0165 (best rival 0.02213), met at 3 of 3 turns (0 of 3 off), E(t) 0.001363 ->
        0.001032 (STS 0.002265), against ``envmap`` 0.09303 -> 0.08914 (HSW 0.0859, out of
        reach: the exact light set scores 0.0875); 15 of 18 targets instead of 12. But on
        ``flame-grace_flame``, ``room-reading_room``, ``sun-spheres`` and ``switch-spheres``
        over the same turns it meets 61 of the 72 targets the default meets all of: ``room``'s
        E(t) against one light per pixel 0.00408 -> 0.00786 (STS 0.0066, lost at every turn),
        its RMSE 0.0366 -> 0.0609; ``sun``'s RMSE at turn -1 0.0151 -> 0.0280; ``flame``'s E(t)
        at turn +1. ``1.3`` on those five cases over the three turns meets 81 of 90 targets
        (the default 84): ``sunsky``'s RMSE against one light per pixel met at every turn
        (0.02958 -> 0.01803, best rival 0.02204), ``sun``'s RMSE 0.01458 -> 0.01125, but six
        of ``room``'s lost (turn -1: E(t) against one light per pixel 0.00319 -> 0.00955, STS
        0.00571). The denser band trades ``sunsky``'s RMSE for ``room``'s E(t), whose bright
        sources lie above the horizon.
    horizon_band
        With ``horizon_density``: the width (standard deviation, degrees of elevation) of the
        band about the horizon where the superpixels are denser; 10 by default.
    horizon_side
        With ``horizon_density``: ``"both"`` (default) sides of the horizon, or ``"below"`` it
        only (the density is even above the horizon).
    """

    n_superpixels: int = 300
    compactness: float = 0.5
    smooth_compactness: float | None = 2.0
    smooth_span: float = 1.0
    smooth_rule: str = "bright"
    smooth_level: float = 1.0
    smooth_neighbours: bool = True
    n_iter_first: int = 100
    n_iter: int = 3
    hysteresis: float = 0.05
    track_hysteresis: float | None = 1.5
    hysteresis_contrast: float | None = 10.0
    subpixel_flow: bool = True
    subpixel_flow_min: float = 0.6
    death_fraction: float = 0.2
    birth_fraction: float = 3.0
    birth_contrast: float = 2.0
    flow_preset: str = "medium"
    flow_rows: int | None = FLOW_ROWS
    flow_refinement: int | None = None
    flow_stride: int | None = None
    flow_descent: int | None = None
    flow_pad: float | None = None
    flow_still: float | None = 1 / 512
    flow_still_levels: int = 16
    flow_still_max: int = 128
    reseed_threshold: float = 0.2
    reseed_local: float | None = 0.5
    reseed_all: float = 0.6
    reseed_sign: float = 0.95
    flow_gate: float | None = 0.5
    flow_gate_min: float = 1.0
    horizon_density: float | None = None
    horizon_band: float = 10.0
    horizon_side: str = "both"

    def __post_init__(self) -> None:
        if int(self.n_superpixels) < 1:
            raise ValueError(f"n_superpixels: must be >= 1, got {self.n_superpixels}")
        if not self.compactness > 0:
            raise ValueError(f"compactness: must be > 0, got {self.compactness}")
        if self.smooth_compactness is not None and not self.smooth_compactness > 0:
            raise ValueError("smooth_compactness: must be > 0 or None, got "
                             f"{self.smooth_compactness}")
        if not self.smooth_span > 0:
            raise ValueError(f"smooth_span: must be > 0, got {self.smooth_span}")
        if self.smooth_rule not in SMOOTH_RULES:
            raise ValueError(f"smooth_rule: {self.smooth_rule!r} is not one of "
                             f"{', '.join(SMOOTH_RULES)}")
        if not self.smooth_level > 0:
            raise ValueError(f"smooth_level: must be > 0, got {self.smooth_level}")
        if not self.subpixel_flow_min >= 0:
            raise ValueError(f"subpixel_flow_min: must be >= 0, got {self.subpixel_flow_min}")
        if self.hysteresis_contrast is not None and not self.hysteresis_contrast >= 0:
            raise ValueError("hysteresis_contrast: must be >= 0 or None, got "
                             f"{self.hysteresis_contrast}")
        if self.flow_gate is not None and not self.flow_gate >= 0:
            raise ValueError(f"flow_gate: must be >= 0 or None, got {self.flow_gate}")
        if not self.flow_gate_min >= 0:
            raise ValueError(f"flow_gate_min: must be >= 0, got {self.flow_gate_min}")
        if self.reseed_local is not None and not 0 <= self.reseed_local <= 1:
            raise ValueError(f"reseed_local: must be in [0, 1] or None, got {self.reseed_local}")
        if self.flow_rows is not None and int(self.flow_rows) < 1:
            raise ValueError(f"flow_rows: must be >= 1 or None, got {self.flow_rows}")
        if self.flow_refinement is not None and not int(self.flow_refinement) >= 0:
            raise ValueError("flow_refinement: must be >= 0 or None, got "
                             f"{self.flow_refinement}")
        if self.flow_stride is not None and not int(self.flow_stride) >= 1:
            raise ValueError(f"flow_stride: must be >= 1 or None, got {self.flow_stride}")
        if self.flow_descent is not None and not int(self.flow_descent) >= 1:
            raise ValueError(f"flow_descent: must be >= 1 or None, got {self.flow_descent}")
        if self.flow_pad is not None and not 0 <= self.flow_pad <= 0.5:
            raise ValueError(f"flow_pad: must be in [0, 0.5] or None, got {self.flow_pad}")
        if self.flow_still is not None and not 0 <= self.flow_still <= 1:
            raise ValueError(f"flow_still: must be in [0, 1] or None, got {self.flow_still}")
        if not 0 <= int(self.flow_still_levels) <= int(self.flow_still_max) <= 255:
            raise ValueError("flow_still_levels and flow_still_max: need 0 <= levels <= max "
                             f"<= 255, got {self.flow_still_levels} and {self.flow_still_max}")
        if not 0 <= self.death_fraction < 1 < self.birth_fraction:
            raise ValueError("death_fraction and birth_fraction: need 0 <= death < 1 < birth")
        if self.horizon_density is not None and not self.horizon_density > 0:
            raise ValueError("horizon_density: must be > 0 or None, got "
                             f"{self.horizon_density}")
        if not self.horizon_band > 0:
            raise ValueError(f"horizon_band: must be > 0, got {self.horizon_band}")
        if self.horizon_side not in HORIZON_SIDES:
            raise ValueError(f"horizon_side: {self.horizon_side!r} is not one of "
                             f"{', '.join(HORIZON_SIDES)}")


@dataclass
class Superpixels:
    """The superpixels of one frame.

    Attributes
    ----------
    labels
        ``(H, W)`` int32 index ``0 .. K-1`` of each pixel's superpixel.
    ids
        ``(K,)`` int64 persistent label of each superpixel.
    births, deaths
        Superpixels born and retired at this frame.
    reseeded
        Superpixels seeded afresh at this frame by a local re-seed (``reseed_local``).
    adjacency
        :func:`~mi_tspenv.sphere.label_adjacency` of ``labels`` when the step computed it (to
        find the superpixels to retire; brought up to date after the retirement), else None:
        the strata take it instead of computing it again.
    """

    labels: np.ndarray
    ids: np.ndarray
    births: int = 0
    deaths: int = 0
    reseeded: int = 0
    adjacency: np.ndarray | None = None


def fibonacci_directions(n: int) -> np.ndarray:
    """``n`` near-uniform unit directions (a Fibonacci sphere), ``(n, 3)``, deterministic."""
    i = np.arange(n) + 0.5
    y = 1.0 - 2.0 * i / n
    r = np.sqrt(np.maximum(0.0, 1.0 - y * y))
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.sin(phi), y, -r * np.cos(phi)], axis=1)


#: ``SuperpixelParams.horizon_side``: the band on both sides of the horizon, or below it only.
HORIZON_SIDES = ("both", "below")


def horizon_warp_y(y: np.ndarray, density: float, band: float,
                   side: str = "both") -> np.ndarray:
    """The up coordinate ``y`` (``cos`` of the polar angle, +y up) of the sphere that
    ``SuperpixelParams.horizon_density`` lays the superpixels out on: ``G(y) = 2 F(y) - 1``,
    ``F`` the cumulative of the density ``1 + (density - 1) exp(-el^2 / (2 band^2))`` over
    ``y`` in ``[-1, 1]`` (``el = asin(y)``, the elevation in degrees, ``band`` in degrees),
    normalised (``side="below"``: the density is 1 above the horizon). An equal-area layout in
    ``G(y)`` (and the longitude) is one of ``density`` times more superpixels per steradian at
    the horizon than far from it."""
    g = np.linspace(-1.0, 1.0, 20001)
    el = np.degrees(np.arcsin(g))
    rho = 1.0 + (float(density) - 1.0) * np.exp(-0.5 * (el / float(band)) ** 2)
    if side == "below":
        rho = np.where(el < 0.0, rho, 1.0)
    cdf = np.concatenate([[0.0], np.cumsum(0.5 * (rho[1:] + rho[:-1]) * np.diff(g))])
    return np.interp(np.asarray(y, dtype=np.float64), g, 2.0 * cdf / cdf[-1] - 1.0)


@cache
def horizon_geometry(height: int, density: float, band: float,
                     side: str = "both") -> tuple[np.ndarray, np.ndarray]:
    """The pixel directions ``(H * 2H, 3)`` and solid angles ``(H * 2H,)`` of an ``H``-row map
    on the sphere of :func:`horizon_warp_y` (the longitude kept, ``y`` warped; each row's
    solid angle that of its band between its warped edges, so they sum to ``4 pi``), read-only:
    what the superpixels' seeding, refinement, births and deaths measure with under
    ``SuperpixelParams.horizon_density``."""
    d = pixel_directions(height).reshape(-1, 3)
    y = d[:, 1]
    y2 = horizon_warp_y(y, density, band, side)
    r = np.sqrt(np.maximum(0.0, 1.0 - y * y))
    r2 = np.sqrt(np.maximum(0.0, 1.0 - y2 * y2))
    scale = np.divide(r2, r, out=np.zeros_like(r), where=r > 0)
    x = np.stack([d[:, 0] * scale, y2, d[:, 2] * scale], axis=1)
    edges = np.cos(np.pi * np.arange(height + 1) / height)
    w_edges = horizon_warp_y(edges, density, band, side)
    row_sa = (w_edges[:-1] - w_edges[1:]) * (np.pi / height)
    sa = np.repeat(row_sa, 2 * height)
    x.setflags(write=False)
    sa.setflags(write=False)
    return x, sa


def _mean(values: np.ndarray) -> np.floating:
    """``values.mean()`` of a non-empty float32 or float64 array (all its axes), bit for bit:
    numpy's own steps (``numpy._core._methods._mean``), the pairwise ``add.reduce`` and the
    division by the count as ``intp``, cast back to the sum's type, without the Python
    around them (several microseconds a call)."""
    total = np.add.reduce(values, axis=None)
    return total.dtype.type(total / np.intp(values.size))


def colour_features(frame: np.ndarray, mean_lum: float | None = None) -> np.ndarray:
    """Per-pixel colour features ``log(1 + rgb / mean luminance)``, ``(P, 3)`` float32
    (:func:`~.flow.log_level`).

    ``mean_lum``, the frame's mean luminance, is computed when not given.
    """
    if mean_lum is None:
        mean_lum = float(luminance(frame).mean())
    return log_level(frame.reshape(-1, 3), max(mean_lum, 1e-12))


def fill_unlabelled(lab: np.ndarray, nb: np.ndarray, group: np.ndarray | None = None,
                    pixels: np.ndarray | None = None) -> None:
    """Give every pixel labelled -1 the label of a labelled 4-neighbour, in place.

    Grows the labelled regions into the holes one ring at a time, so a connected region stays
    connected. With ``group``, a pixel only takes labels from neighbours of its own group.
    ``pixels``: the flat indices of every pixel labelled -1, when known (else found).
    """
    fill = _kernels().fill_unlabelled

    if pixels is None:
        pixels = np.flatnonzero(lab < 0)
    fill(lab, nb, np.empty(0, np.int64) if group is None else group, group is not None, pixels)


def enforce_connectivity(lab: np.ndarray, height: int, group: np.ndarray | None = None,
                         pixels: np.ndarray | None = None) -> None:
    """Keep the largest connected piece of every label, hand the rest to neighbours, in place.

    Parameters
    ----------
    lab
        ``(P,)`` flat labels (``>= 0``) of an ``height x 2 height`` map.
    height
        Map height.
    group
        Optional ``(P,)`` group of each pixel: fragments are only handed to labels of the same
        group (used when splitting one region into parts).
    pixels
        Optional ascending flat indices of the only pixels whose labels may be in pieces (they
        must hold every pixel of those labels): the work is then in proportion to them, with
        the same result.
    """
    kernels = _kernels()
    drop_stray_pieces = kernels.drop_stray_pieces
    drop_stray_pieces_of = kernels.drop_stray_pieces_of

    w = 2 * height
    sa = flat_solid_angles(height)
    if pixels is not None:
        stray = drop_stray_pieces_of(lab, pixels, neighbour_indices(height), sa,
                                     int(lab.max()) + 1)
    else:
        comp, n = connected_components(lab.reshape(height, w))
        stray = drop_stray_pieces(lab, comp.ravel(), n, sa)
    if stray.size:
        fill_unlabelled(lab, neighbour_indices(height), group, stray)


class TemporalSuperpixels:
    """Online temporal superpixels: call :meth:`step` with each frame in order.

    Parameters
    ----------
    params
        :class:`SuperpixelParams`.
    """

    def __init__(self, params: SuperpixelParams | None = None) -> None:
        self.params = params or SuperpixelParams()
        self._prev_frame: np.ndarray | None = None
        self._prev_lum: np.ndarray | None = None
        self._prev_ids_map: np.ndarray | None = None  # (H, W) persistent labels
        # the last frame's persistent labels (ascending) and their mean log intensities
        self._q_ids = np.empty(0, np.int64)
        self._q_mean = np.empty(0)
        self._carry: np.ndarray | None = None  # (H, W, 2) flow the rounding left out
        self._next_id = 0
        self.timings_ms: dict[str, float] = {}
        #: Whether the last :meth:`step` re-seeded (see ``reseed_threshold``).
        self.reseeded = False
        #: The last step's :func:`~mi_tspenv.tsp.flow.flow_residual` (0: none).
        self.flow_residual = 0.0
        #: Whether the last step took the flow as zero without running DIS (``flow_still``).
        self.flow_skipped = False
        #: The ``(H, W, 2)`` backward flow the last :meth:`step` carried the labels with (None
        #: when it seeded them afresh).
        self.last_flow: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous frame: the next frame is seeded afresh (after a cut)."""
        self._prev_frame = None
        self._prev_lum = None
        self._prev_ids_map = None
        self._q_ids = np.empty(0, np.int64)
        self._q_mean = np.empty(0)
        self._carry = None

    def step(self, frame: np.ndarray, lum: np.ndarray | None = None) -> Superpixels:
        """Superpixels of the next frame, with labels carried over from the previous one.

        ``lum``, the ``(H, W)`` luminance of the frame, is computed when not given. Stage
        timings (ms) of the call are left in :attr:`timings_ms` (``flow``, ``refine``).
        """
        kernels = _kernels()
        region_sums = kernels.region_sums
        renumber = kernels.renumber
        zero_still = kernels.zero_still
        p = self.params

        h = frame.shape[0]
        self._k_eff = min(int(p.n_superpixels), 2 * h * h)
        if lum is None:
            lum = luminance(frame)
        t0 = time.perf_counter()
        if self._prev_frame is not None and self._prev_frame.shape != frame.shape:
            self.reset()
        self.reseeded, self.flow_residual, self.last_flow = False, 0.0, None
        self.flow_skipped = False
        local = None  # pixels to seed afresh (reseed_local)
        n_local = 0
        if self._prev_frame is not None:
            images = tone_map_pair(self._prev_frame, frame, (self._prev_lum, lum))
            if p.flow_still is not None and still_pair(images, float(p.flow_still),
                                                        int(p.flow_still_levels),
                                                        int(p.flow_still_max)):
                flow = np.zeros(frame.shape[:2] + (2,), np.float32)  # nothing to follow
                self.flow_skipped = True
            else:
                flow = backward_flow(self._prev_frame, frame, p.flow_preset, images,
                                     p.flow_rows, p.flow_refinement, p.flow_stride,
                                     p.flow_descent, p.flow_pad)
            gate_min = p.flow_gate_min if p.flow_gate is not None else np.inf
            # the residual, the vectors' lengths and the flow gate's sums in one pass
            self.flow_residual, length, still, moved = flow_checks(flow, images, gate_min)
            if self.flow_residual > p.reseed_threshold:
                if p.reseed_local is not None and self.flow_residual <= p.reseed_all:
                    local = self._local_reseed(warp_labels(self._prev_ids_map, flow).ravel(),
                                               flow_difference(flow, images).ravel(), h)
                if local is None:
                    self.reset()  # a scene cut, or a motion the flow could not follow
                    self.reseeded = True
        hysteresis = p.hysteresis
        contrast = np.inf
        if self._prev_frame is None:
            ids_map = self._seed(h)
            n_iter = p.n_iter_first
        else:
            if p.flow_gate is not None:
                flow, length = self._gate_flow(flow, length, still, moved)
            if p.subpixel_flow:
                moving = None
                if p.subpixel_flow_min > 0:
                    moving = length >= p.subpixel_flow_min
                if self._carry is not None:
                    flow = flow + self._carry
                self._carry = flow - np.rint(flow)
                if moving is not None:  # numpy.where(moving[..., None], carry, 0.0), in place
                    zero_still(self._carry, moving)
            ids_map = warp_labels(self._prev_ids_map, flow).ravel()
            self.last_flow = flow
            n_iter = p.n_iter
            if local is not None and local.size:
                ids_map, n_local = self._seed_pixels(ids_map, local, h)
                n_iter = p.n_iter_first
            if p.track_hysteresis is not None:
                hysteresis = p.track_hysteresis
                if p.hysteresis_contrast is not None:
                    contrast = float(p.hysteresis_contrast)
        t1 = time.perf_counter()
        ids, lab = unique_inverse(ids_map)
        mean_lum = float(_mean(lum))
        q = log_level(lum.ravel(), max(mean_lum, 1e-12))
        self._refine(lab, colour_features(frame, mean_lum), h, n_iter, hysteresis, contrast,
                     None if p.smooth_compactness is None
                     else self._colour_weights(lab, q, h, ids.size))
        enforce_connectivity(lab, h)
        sa_pix = flat_solid_angles(h)
        wq = sa_pix * q
        lab, ids, births = self._give_birth(lab, ids, h, q)
        lab, ids, deaths, pairs = self._retire(lab, ids, h, q, wq)
        # the superpixels' sums before they are numbered again without the labels left empty
        wq_sum, sa, count = region_sums(lab, wq, sa_pix, ids.size)
        used = count.nonzero()[0]
        index = np.full(ids.size, -1, np.int64)
        index[used] = np.arange(used.size)
        if pairs is not None and used.size < ids.size:  # renumbered: so are the pairs
            pairs = index[pairs]  # in order: the new numbers keep the order of the old
        ids = ids[used]
        labels, ids_map = renumber(lab, index, ids)
        self._prev_frame, self._prev_lum = frame, lum
        self._prev_ids_map = ids_map.reshape(h, 2 * h)
        self._q_ids, self._q_mean = ids, wq_sum[used] / sa[used]
        self.timings_ms = {"flow": (t1 - t0) * 1e3, "refine": (time.perf_counter() - t1) * 1e3}
        return Superpixels(labels.reshape(h, 2 * h), ids, births, deaths, n_local, pairs)

    # -- stages ------------------------------------------------------------------------------

    def _last_q_mean(self, pid: int) -> float | None:
        """The last frame's mean log intensity of the superpixel of persistent label ``pid``
        (None: it was not there)."""
        j, hit = find_sorted(self._q_ids, pid)
        return float(self._q_mean[j]) if hit else None

    def _geometry(self, height: int) -> tuple[np.ndarray, np.ndarray]:
        """The pixel directions and solid angles the layout is measured with: the map's own,
        or with ``horizon_density`` those of :func:`horizon_geometry`."""
        p = self.params
        if p.horizon_density is None:
            return pixel_directions(height).reshape(-1, 3), flat_solid_angles(height)
        return horizon_geometry(height, float(p.horizon_density), float(p.horizon_band),
                                p.horizon_side)

    def _target_sa(self) -> float:
        # K is at most the pixel count (a tiny frame: one pixel per superpixel)
        return 4.0 * np.pi / getattr(self, "_k_eff", self.params.n_superpixels)

    def _seed(self, height: int) -> np.ndarray:
        from scipy.spatial import cKDTree

        k = min(int(self.params.n_superpixels), 2 * height * height)
        centres = fibonacci_directions(k)
        _, nearest = cKDTree(centres).query(self._geometry(height)[0])
        ids = self._next_id + nearest.astype(np.int64)
        self._next_id += k
        return ids

    def _local_reseed(self, ids_map: np.ndarray, difference: np.ndarray,
                      height: int) -> np.ndarray | None:
        """The pixels to seed afresh: those of the superpixels of ``ids_map`` (persistent
        labels, flat, carried by the flow) mismatched (:func:`~.flow.flow_difference` beyond
        ``RESIDUAL_LEVELS``) on more than ``reseed_local`` of their solid angle; None (re-seed
        everything) when their mismatch is not one-signed (``reseed_sign``): content the flow
        lost, not light switched on or off."""
        region_sums = _kernels().region_sums

        sa = flat_solid_angles(height)
        ids, lab = unique_inverse(ids_map)
        bad_sa = sa * (np.abs(difference) > RESIDUAL_LEVELS)
        signed = bad_sa * difference
        bad, sp_sa, _ = region_sums(lab, bad_sa, sa, ids.size)
        sums, size, _ = region_sums(lab, signed, np.abs(signed), ids.size)
        redo = bad > self.params.reseed_local * sp_sa
        if not redo.any():
            return np.empty(0, np.int64)
        # per superpixel |sum d| / sum |d|, weighted by its mismatched solid angle
        if np.abs(sums[redo]).sum() < self.params.reseed_sign * size[redo].sum():
            return None
        return redo[lab].nonzero()[0]

    def _gate_flow(self, flow: np.ndarray, length: np.ndarray, still: int, moved: int
                   ) -> tuple[np.ndarray, np.ndarray]:
        """``flow`` with its vectors of at least ``flow_gate_min`` pixels set to zero when, over
        the pixels they move, they explain less than ``flow_gate`` of the frame's change: the
        tone-mapped ``|cur - prev|`` summed there (``still``) falls by less than that fraction
        when ``prev`` is pulled along the flow (``moved``; :func:`~.flow.flow_checks`); and the
        length of its vectors (``length``, ``numpy.hypot``)."""
        zero_still = _kernels().zero_still

        far = length >= self.params.flow_gate_min
        if not far.any():
            return flow, length
        if still - moved >= self.params.flow_gate * still:
            return flow, length
        # numpy.where(far[..., None], 0, flow); the length of a zero vector is 0
        gated = flow.copy()
        zero_still(gated, ~far)
        return gated, np.where(far, np.float32(0.0), length)

    def _seed_pixels(self, ids_map: np.ndarray, pix: np.ndarray,
                     height: int) -> tuple[np.ndarray, int]:
        """``ids_map`` with the pixels ``pix`` given new labels (nearest of the first frame's
        centres, as :meth:`_seed`), and how many new labels."""
        from scipy.spatial import cKDTree

        k = min(int(self.params.n_superpixels), 2 * height * height)
        _, nearest = cKDTree(fibonacci_directions(k)).query(self._geometry(height)[0][pix])
        out = ids_map.copy()
        out[pix] = self._next_id + nearest.astype(np.int64)
        self._next_id += k
        return out, int(np.unique(nearest).size)

    def _colour_weights(self, lab: np.ndarray, q: np.ndarray, height: int,
                        k: int) -> np.ndarray:
        """Per label of ``lab`` (``0 .. k-1``), ``1 / m_k^2`` (``smooth_compactness``): linear
        from ``1 / smooth_compactness^2`` to ``1 / compactness^2`` in the share ``t_k`` in
        ``[0, 1]`` of ``smooth_rule`` (``q``: the frame's log intensity), in one kernel
        (:func:`~._superpixel_kernels.colour_weights`)."""
        colour_weights = _kernels().colour_weights

        p = self.params
        span = p.smooth_rule == "span"
        smooth = 1.0 / p.smooth_compactness**2
        return colour_weights(lab, q, height, k, span,
                              float(p.smooth_span if span else p.smooth_level),
                              bool(p.smooth_neighbours), smooth, 1.0 / p.compactness**2 - smooth)

    def _refine(self, lab: np.ndarray, feats: np.ndarray, height: int, n_iter: int,
                hysteresis: float, contrast: float = np.inf,
                weights: np.ndarray | None = None) -> None:
        """SLIC iterations restricted to boundary pixels and neighbouring labels, in place.

        A pixel changes label only when that brings it closer than ``1 - hysteresis`` times its
        current distance, so that an unchanged frame leaves the superpixels unchanged; one
        whose colour term exceeds ``contrast`` with ``1 - params.hysteresis``. ``weights``: the
        colour weight ``1 / m_k^2`` of each label (None: ``1 / compactness^2``); the contrast
        test stays in the colour units of ``compactness``.
        """
        refine = _kernels().refine

        inv_m2 = 1.0 / self.params.compactness**2
        if weights is not None:
            contrast, inv_m2 = contrast / inv_m2, weights
        x, sa = self._geometry(height)
        refine(lab, feats, x, sa, height, int(n_iter),
               float(hysteresis), inv_m2,
               1.0 / self._target_sa(), contrast, float(self.params.hysteresis))

    def _retire(self, lab: np.ndarray, ids: np.ndarray, height: int, q: np.ndarray,
                wq: np.ndarray):
        """Retire superpixels shrunk below ``death_fraction`` of the target solid angle, unless
        they stand out from their surroundings (a small bright light keeps its superpixel).

        ``wq`` is ``q`` times the pixel solid angles. Returns the labels, ids, the number
        retired and the label adjacency of the labels returned when it was computed (None
        when not)."""
        kernels = _kernels()
        adjacency_after_fill = kernels.adjacency_after_fill
        neighbour_means = kernels.neighbour_means
        pixels_of = kernels.pixels_of
        region_sums = kernels.region_sums

        sa_pix = self._geometry(height)[1]  # sizes on the layout's sphere
        if self.params.horizon_density is not None:
            wq = sa_pix * q
        wq_sum, sa, _ = region_sums(lab, wq, sa_pix, ids.size)
        small = (sa < self.params.death_fraction * self._target_sa()).nonzero()[0]
        if small.size == 0 or small.size == ids.size:
            return lab, ids, 0, None
        q_mean = wq_sum / np.maximum(sa, 1e-300)
        pairs = label_adjacency(lab.reshape(height, 2 * height))
        contrast = np.abs(q_mean - neighbour_means(pairs, q_mean, sa))
        dead = small[contrast[small] < 0.5 * self.params.birth_contrast]
        if dead.size == 0:
            return lab, ids, 0, pairs
        is_dead = np.zeros(ids.size, dtype=bool)
        is_dead[dead] = True
        gone = pixels_of(lab, is_dead)
        lab[gone] = -1
        nb = neighbour_indices(height)
        fill_unlabelled(lab, nb, pixels=gone)
        return (lab, ids, int(dead.size), adjacency_after_fill(pairs, is_dead, lab, gone, nb))

    def _give_birth(self, lab: np.ndarray, ids: np.ndarray, height: int, q: np.ndarray):
        """New superpixels where one has grown too large (the flow stretched it or left a gap)
        or holds two intensity levels (a light appeared inside it)."""
        kernels = _kernels()
        group_by_label = kernels.group_by_label
        pixels_of = kernels.pixels_of
        sums_min_max = kernels.sums_min_max

        k = ids.size
        sa, q_min, q_max = sums_min_max(lab, self._geometry(height)[1], q, k)
        big = sa > self.params.birth_fraction * self._target_sa()
        mixed = (q_max - q_min) > self.params.birth_contrast
        todo = (big | mixed).nonzero()[0]
        if todo.size == 0:
            return lab, ids, 0
        x = self._geometry(height)[0]
        is_todo = np.zeros(k, dtype=bool)
        is_todo[todo] = True
        cut = pixels_of(lab, is_todo)  # the pixels of the superpixels to cut, in order
        order, bounds = group_by_label(lab[cut], k)
        new_ids = []
        for s in todo.tolist():
            pix = cut[order[bounds[s] : bounds[s + 1]]]
            if mixed[s]:
                qp = q[pix]
                bright = qp > 0.5 * (q_max[s] + q_min[s])
                # the part that looks like the superpixel did on the last frame keeps its label
                before = self._last_q_mean(int(ids[s]))
                if before is None:
                    keep_bright = bright.sum() * 2 > bright.size
                else:
                    keep_bright = (abs(_mean(qp[bright]) - before)
                                   < abs(_mean(qp[~bright]) - before))
                born = pix[~bright] if keep_bright else pix[bright]
            else:
                a = pix[np.argmin(x[pix] @ x[pix].mean(axis=0))]
                b = pix[np.argmin(x[pix] @ x[a])]
                born = pix[(x[pix] @ x[b]) > (x[pix] @ x[a])]
            lab[born] = k + len(new_ids)
            new_ids.append(self._next_id)
            self._next_id += 1
        ids = np.concatenate([ids, np.array(new_ids, dtype=np.int64)])
        # only the superpixels cut here can be in pieces
        enforce_connectivity(lab, height, pixels=cut)
        return lab, ids, len(new_ids)
