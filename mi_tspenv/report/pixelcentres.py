"""Rendering with every camera ray through a pixel centre, so that all methods shade the same
surface points.

``mi.render`` jitters each film sample inside its pixel. At the small films of the study
(64 x 64) the resulting anti-aliasing noise at object edges is as large as the differences
between light sets (at 4 spp, two seeds of one ``manylights`` render differ by an RMSE of 0.029
on ``grace_flame``; the methods differ from the reference by 0.010-0.025). Here the camera ray of
pixel ``(r, c)`` always goes through ``((c + 0.5) / W, (r + 0.5) / H)`` of the film, for every
sample; the integrator's own random numbers (light and BSDF sampling) come from a sampler seeded
per pass. A deterministic integrator (``manylights``) then gives one exact value per pixel, a
Monte Carlo one (``direct`` with ``envmap`` or ``tspenvmap`` in ``strata`` mode) converges to
that same value, and the metrics compare illumination alone.

With ``subpixels=k`` the rays go through the centres of a ``k x k`` grid in each pixel instead,
the same points for every render, and a pixel is the mean of its grid: the image at ``k`` times
the resolution through its pixel centres, box-filtered back. At one point per pixel a few
pixels where a glossy surface magnifies the environment (the grazing rims of a sphere) can hold
most of an image's error, and which light each of them happens to see decides a comparison;
the grid measures the error of the pixel's area, as a renderer's box filter shows it.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

#: Samples per pixel traced in one pass (bounds the wavefront: 64 x 64 x 1024 = 4 M lanes).
PASS_SPP = 1024


def render_centres(scene, spp: int = 1, seed: int = 0, sampler: str = "independent",
                   pass_spp: int = PASS_SPP, integrator=None, subpixels: int = 1) -> np.ndarray:
    """Render ``scene`` with all camera rays through pixel centres (or through the centres of a
    grid in each pixel).

    Parameters
    ----------
    scene
        A loaded Mitsuba scene (its first sensor and film give the camera and the size).
    spp
        Samples per pixel (integrator estimates averaged per pixel).
    seed
        Sampler seed; pass ``p`` of a multi-pass render uses ``seed * 7919 + p``. The seed is
        opaque to the JIT, so changing it never recompiles the kernel.
    sampler
        Mitsuba sampler plugin for the integrator's random numbers (``independent``,
        ``multijitter``, ``ldsampler``, ...). A stratified sampler is given the pass's own
        sample count, so each pass is a complete stratified pattern.
    pass_spp
        Largest number of samples per pixel traced at once (over all its grid points).
    integrator
        Integrator to use (default: the scene's).
    subpixels
        ``k``: the camera rays of a pixel go through the centres of a ``k x k`` grid of it,
        ``spp`` samples through each (a pass's samples at a point are a complete pattern of
        the sampler; a pass holds at most ``pass_spp / k^2`` of them), and the pixel is their
        mean. 1 (default): its centre.

    Returns
    -------
    numpy.ndarray
        ``(H, W, 3)`` float32 linear RGB.
    """
    spp = int(spp)
    if spp < 1:
        raise ValueError(f"spp: must be >= 1, got {spp}")
    k = int(subpixels)
    if k < 1:
        raise ValueError(f"subpixels: must be >= 1, got {subpixels}")
    sensor = scene.sensors()[0]
    w, h = (int(x) for x in sensor.film().crop_size())
    integ = integrator if integrator is not None else scene.integrator()
    n = w * h
    # grid points: the pixel centres of the film k times as fine, in its row-major order
    wk, hk = w * k, h * k
    acc = np.zeros((n, 3), dtype=np.float64)
    done = 0
    p = 0
    while done < spp:
        s = min(max(int(pass_spp) // (k * k), 1), spp - done)
        smp = mi.load_dict({"type": sampler, "sample_count": s})
        smp.set_samples_per_wavefront(s)
        smp.seed(dr.opaque(mi.UInt32, (int(seed) * 7919 + p) & 0xFFFFFFFF), n * k * k * s)
        # the pass size stays opaque too: one kernel for every sample count
        point = dr.arange(mi.UInt32, n * k * k * s) // dr.opaque(mi.UInt32, s)
        x = mi.Float(point % wk)
        y = mi.Float(point // wk)
        pos = mi.Point2f((x + 0.5) / wk, (y + 0.5) / hk)
        rays, weight = sensor.sample_ray(0.0, 0.5, pos, mi.Point2f(0.5))
        value, _, _ = integ.sample(scene, smp, rays)
        value = mi.Color3f(value) * weight
        if k > 1:
            point = (point // wk // k) * w + (point % wk) // k  # the pixel of each point
        if s > 1 or k > 1:
            total = dr.zeros(mi.Color3f, n)
            dr.scatter_reduce(dr.ReduceOp.Add, total, value, point)
            value = total
        acc += np.asarray(value, dtype=np.float64).T
        done += s
        p += 1
    return (acc / (spp * k * k)).reshape(h, w, 3).astype(np.float32)
