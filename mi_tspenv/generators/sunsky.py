"""``sunsky``: a day time-lapse of Mitsuba's own ``sunsky`` emitter, baked to lat-long frames.

What it models
--------------
A clear day at a place and date (Tokyo, 10 July 2010 by default), from before sunrise to after
sunset: the sun rises, crosses the sky and sets. Each frame evaluates Mitsuba 3's ``sunsky``
emitter (Hosek-Wilkie sky and sun, ``turbidity``, ``albedo``, time and location as Mitsuba
parametrises them) for the direction of every pixel of the upper hemisphere. On top of what the
emitter gives:

- the sun disk (0.53 degrees, smaller than a pixel at usual sizes) is integrated rather than
  point-sampled: its radiance is evaluated at 64 points of the disk and their power is splatted
  into the pixels that hold them, so the sun's power is exact at every resolution;
- the lower hemisphere is a Lambertian ground of albedo ``ground_albedo`` lit by the sky and sun
  (``albedo * E / pi``; Mitsuba's emitter is black below the horizon);
- while the sun is below the horizon (where the sky model is zero) the sky is that of a sun on
  the horizon, fading by ``exp(elevation / 4 degrees)``, plus a faint ``night`` floor, so frames
  darken smoothly and are never all black.

Mitsuba's ``sunsky`` local frame has +z up; lat-long maps (and Mitsuba's ``envmap``) have +y up:
a map direction ``(x, y, z)`` is the emitter's ``(x, -z, y)``. The active Mitsuba variant is used
when it is an RGB one (``scalar_rgb``, ``llvm_ad_rgb``, ``cuda_ad_rgb``...); vectorised variants
evaluate every pixel, ``scalar_rgb`` evaluates a table over (zenith angle, azimuth from the sun),
which is exact in the zenith angle and interpolated in azimuth (the model is symmetric about the
sun's vertical plane). Other variants evaluate in a temporary RGB variant. Mitsuba is imported
only when a frame is made.

Radiance (``scale = 10``): daytime sky 0.1-3, twilight sky 0.02-0.2, ground 0.01-1.5; the sun's
pixels 1e3-2e5 (its power is fixed, so its pixels are brighter at higher resolutions).

Parameters
----------
start_hour, end_hour : float
    Local time of the first and last frame's interval (default 4.0 and 19.5); frame ``i`` is at
    ``start + (end - start) (i + 0.5) / n_frames``.
latitude, longitude, timezone : float
    Location, degrees and hours (default Tokyo: 35.6894, 139.6917, 9).
year, month, day : int
    Date (default 2010, 7, 10).
turbidity : float
    Atmospheric turbidity in [1, 10] (default 3).
albedo : float
    Ground albedo of the sky model (default 0.3).
ground_albedo : float or None
    Albedo of the visible ground (default: ``albedo``).
sun_scale, sky_scale : float
    Scales of the sun and of the sky (default 1).
scale : float
    Scale of the whole frame (default 10).
night : float
    Night-sky radiance floor before ``scale`` (default 2e-4).
azimuth_deg : float
    Rotation of the scene about the vertical axis in degrees (default 0).
sun_aperture : float
    Apparent diameter of the sun in degrees (default 0.5338).
"""

from __future__ import annotations

import contextlib
from functools import lru_cache

import numpy as np

from ..sphere import direction_to_pixel, pixel_directions, row_solid_angles
from . import register

_N_SUN = 64  # points of the sun disk
_N_AZ = 64  # azimuth samples of the scalar table
_MIN_ELEV = np.radians(0.5)  # the sky model's sun is kept at least this high
_FADE = np.radians(4.0)  # e-folding of the twilight below the horizon
_EMITTERS: dict[tuple, _Sunsky] = {}


def _rot_y(az: float) -> np.ndarray:
    c, s = np.cos(az), np.sin(az)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def to_sky(d: np.ndarray, azimuth: float = 0.0) -> np.ndarray:
    """Map-frame directions ``(..., 3)`` (+y up) to the ``sunsky`` emitter's frame (+z up)."""
    d = np.asarray(d, dtype=np.float64) @ _rot_y(azimuth).T
    return np.stack([d[..., 0], -d[..., 2], d[..., 1]], axis=-1)


def from_sky(s: np.ndarray, azimuth: float = 0.0) -> np.ndarray:
    """Inverse of :func:`to_sky`."""
    s = np.asarray(s, dtype=np.float64)
    d = np.stack([s[..., 0], s[..., 2], -s[..., 1]], axis=-1)
    return d @ _rot_y(azimuth)


class _Sunsky:
    """Three ``sunsky`` emitters of one variant: a clock (time -> sun), the sky, the sun."""

    def __init__(self, mi, turbidity: float, albedo: float, latitude: float, longitude: float,
                 timezone: float, year: int, month: int, day: int, aperture: float) -> None:
        base = {"type": "sunsky", "turbidity": float(turbidity), "albedo": float(albedo),
                "sun_aperture": float(aperture)}
        self.mi = mi
        self.clock = mi.load_dict({**base, "latitude": float(latitude),
                                   "longitude": float(longitude), "timezone": float(timezone),
                                   "year": int(year), "month": int(month), "day": int(day),
                                   "hour": 12.0, "minute": 0.0, "second": 0.0})
        up = [0.0, 0.3, 0.95]
        self.sky = mi.load_dict({**base, "sun_direction": up, "sun_scale": 0.0})
        self.sun = mi.load_dict({**base, "sun_direction": up, "sky_scale": 0.0})
        self.p_clock = mi.traverse(self.clock)
        self.p_sky = mi.traverse(self.sky)
        self.p_sun = mi.traverse(self.sun)
        self.scalar = mi.variant().startswith("scalar")

    def sun_direction(self, hour: float) -> np.ndarray:
        """Unit sun direction (emitter frame) at local time ``hour``."""
        self.p_clock["hour"] = float(hour)
        self.p_clock.update()
        d = np.array(self.p_clock["sun_direction"], dtype=np.float64).ravel()[:3]
        return d / np.linalg.norm(d)

    def _set_sun(self, params, d: np.ndarray) -> None:
        params["sun_direction"] = self.mi.Vector3f(*(float(x) for x in d))
        params.update()

    def eval(self, emitter, s: np.ndarray) -> np.ndarray:
        """Radiance ``(N, 3)`` of ``emitter`` towards directions ``s`` ``(N, 3)`` (its frame)."""
        mi = self.mi
        if s.shape[0] == 0:
            return np.zeros((0, 3))
        if self.scalar:
            si = mi.SurfaceInteraction3f()
            out = np.empty((s.shape[0], 3))
            vec = mi.Vector3f
            for k, (x, y, z) in enumerate((-s).tolist()):
                si.wi = vec(x, y, z)
                out[k] = emitter.eval(si)
            return out
        import drjit as dr

        si = dr.zeros(mi.SurfaceInteraction3f, s.shape[0])
        w = (-s).astype(np.float32)
        si.wi = mi.Vector3f(mi.Float(w[:, 0]), mi.Float(w[:, 1]), mi.Float(w[:, 2]))
        return np.array(emitter.eval(si), dtype=np.float64).T

    def sky_radiance(self, sun: np.ndarray, s: np.ndarray, rows: np.ndarray,
                     theta: np.ndarray) -> np.ndarray:
        """Sky radiance ``(N, 3)`` towards ``s`` (pixels of rows ``rows``, zenith ``theta``)."""
        self._set_sun(self.p_sky, sun)
        if not self.scalar:
            return self.eval(self.sky, s)
        # Table over (row zenith angle, |azimuth - sun azimuth|), denser near the sun.
        phi_sun = np.arctan2(sun[1], sun[0])
        k = np.arange(_N_AZ) / (_N_AZ - 1)
        dphi = np.pi * k * k
        urows, inv = np.unique(rows, return_inverse=True)
        th = theta[urows]
        st, ct = np.sin(th)[:, None], np.cos(th)[:, None]
        grid = np.stack([st * np.cos(phi_sun + dphi), st * np.sin(phi_sun + dphi),
                         np.broadcast_to(ct, (th.size, _N_AZ))], axis=-1)
        table = self.eval(self.sky, grid.reshape(-1, 3)).reshape(th.size, _N_AZ, 3)
        rel = np.abs((np.arctan2(s[:, 1], s[:, 0]) - phi_sun + np.pi) % (2 * np.pi) - np.pi)
        kf = (_N_AZ - 1) * np.sqrt(np.clip(rel / np.pi, 0.0, 1.0))
        k0 = np.minimum(kf.astype(np.int64), _N_AZ - 2)
        f = (kf - k0)[:, None]
        return table[inv, k0] * (1.0 - f) + table[inv, k0 + 1] * f

    def sun_samples(self, sun: np.ndarray, aperture: float) -> tuple[np.ndarray, np.ndarray]:
        """Points of the sun disk ``(K, 3)`` (emitter frame) and the power ``(K, 3)`` of each."""
        self._set_sun(self.p_sun, sun)
        half = 0.5 * np.radians(aperture)
        k = np.arange(_N_SUN) + 0.5
        r = half * np.sqrt(k / _N_SUN) * 0.999
        psi = k * np.pi * (3.0 - np.sqrt(5.0))
        t1 = np.cross(sun, [0.0, 0.0, 1.0] if abs(sun[2]) < 0.9 else [1.0, 0.0, 0.0])
        t1 /= np.linalg.norm(t1)
        t2 = np.cross(sun, t1)
        pts = (np.cos(r)[:, None] * sun + np.sin(r)[:, None]
               * (np.cos(psi)[:, None] * t1 + np.sin(psi)[:, None] * t2))
        omega = 2.0 * np.pi * (1.0 - np.cos(half))
        radiance = np.nan_to_num(self.eval(self.sun, pts), nan=0.0, posinf=0.0, neginf=0.0)
        return pts, np.maximum(radiance, 0.0) * (omega / _N_SUN)


def _variant_context():
    """Context in which an RGB Mitsuba variant is active (the current one when it is RGB)."""
    import mitsuba as mi

    from ..llvm import llvm_usable
    from ..render.variant import LLVM_VARIANT, SCALAR_VARIANT, ensure_variant

    current = mi.variant() or ensure_variant()
    if current.endswith("_rgb"):
        return contextlib.nullcontext()
    name = LLVM_VARIANT if (llvm_usable() and LLVM_VARIANT in mi.variants()) else SCALAR_VARIANT
    return mi.variant_context(name)


def _emitters(key: tuple) -> _Sunsky:
    import mitsuba as mi

    full = (mi.variant(),) + key
    em = _EMITTERS.get(full)
    if em is None:
        if len(_EMITTERS) >= 4:
            _EMITTERS.pop(next(iter(_EMITTERS)))
        em = _EMITTERS[full] = _Sunsky(mi, *key)
    return em


@lru_cache(maxsize=4)
def _geometry(height: int, azimuth: float):
    """Sky pixels of a map: their rows, emitter-frame directions, the rows' sky fractions."""
    width = 2 * height
    theta_edges = np.pi * np.arange(height + 1) / height
    c_top, c_bot = np.cos(theta_edges[:-1]), np.cos(theta_edges[1:])
    frac = np.clip(c_top / (c_top - c_bot), 0.0, 1.0)  # part of each row above the horizon
    rows = np.nonzero(frac > 0)[0]
    d = pixel_directions(height)[rows].reshape(-1, 3)
    s = to_sky(d, azimuth)
    row_of = np.repeat(rows, width)
    theta = np.pi * (np.arange(height) + 0.5) / height
    return rows, row_of, s, frac, theta


@register("sunsky")
def sunsky(i: int, n_frames: int, height: int, *, start_hour: float = 4.0,
           end_hour: float = 19.5, latitude: float = 35.6894, longitude: float = 139.6917,
           timezone: float = 9.0, year: int = 2010, month: int = 7, day: int = 10,
           turbidity: float = 3.0, albedo: float = 0.3, ground_albedo: float | None = None,
           sun_scale: float = 1.0, sky_scale: float = 1.0, scale: float = 10.0,
           night: float = 2e-4, azimuth_deg: float = 0.0,
           sun_aperture: float = 0.5338) -> np.ndarray:
    """Frame ``i`` of the ``sunsky`` time-lapse (see the module docstring).

    Parameters
    ----------
    i
        Frame index, ``0 <= i < n_frames``.
    n_frames
        Length of the sequence: the day is split into that many intervals.
    height
        Map height ``H``; the frame is ``H x 2H``.
    start_hour, end_hour, latitude, longitude, timezone, year, month, day, turbidity, albedo,
    ground_albedo, sun_scale, sky_scale, scale, night, azimuth_deg, sun_aperture
        See the module docstring.

    Returns
    -------
    ndarray
        ``(H, 2H, 3)`` float32 linear RGB radiance, finite and non-negative.
    """
    height = int(height)
    width = 2 * height
    az = float(np.radians(azimuth_deg))
    hour = start_hour + (end_hour - start_hour) * (i + 0.5) / n_frames
    rows, row_of, s, frac, theta = _geometry(height, az)
    key = (float(turbidity), float(albedo), float(latitude), float(longitude), float(timezone),
           int(year), int(month), int(day), float(sun_aperture))
    with _variant_context():
        em = _emitters(key)
        sun = em.sun_direction(hour)
        elev = float(np.arcsin(np.clip(sun[2], -1.0, 1.0)))
        fade = 1.0
        sky_sun = sun
        if elev < _MIN_ELEV:
            fade = float(np.exp((elev - _MIN_ELEV) / _FADE))
            horiz = np.hypot(sun[0], sun[1])
            h = np.array([sun[0], sun[1]]) / horiz if horiz > 1e-9 else np.array([1.0, 0.0])
            sky_sun = np.array([h[0] * np.cos(_MIN_ELEV), h[1] * np.cos(_MIN_ELEV),
                                np.sin(_MIN_ELEV)])
        sky = em.sky_radiance(sky_sun, s, row_of, theta)
        pts, sun_power = em.sun_samples(sun, sun_aperture)
    sky = np.where(np.isfinite(sky), sky, 0.0).astype(np.float32)
    sky = np.maximum(sky, 0.0) * np.float32(sky_scale * fade) + np.float32(night)
    sky = sky.reshape(rows.size, width, 3)
    sun_power = sun_power * sun_scale
    # Ground: Lambertian, lit by the sky and the sun above the horizon.
    sa = row_solid_angles(height)
    d_sun = from_sky(pts, az)
    cos_w = (np.maximum(pixel_directions(height)[rows, 0, 1], 0.0) * frac[rows] * sa[rows])
    irr = np.einsum("rwc,r->c", sky, cos_w.astype(np.float32)).astype(np.float64)
    irr += (sun_power * np.maximum(d_sun[:, 1:2], 0.0)).sum(axis=0)
    ground = (albedo if ground_albedo is None else ground_albedo) * irr / np.pi
    frame = np.empty((height, width, 3), dtype=np.float32)
    frame[:] = ground.astype(np.float32)
    f = frac[rows].astype(np.float32)[:, None, None]
    frame[rows] = sky * f + frame[rows] * (1.0 - f)
    # The sun: each disk point's power into the pixel that holds it.
    r, c = direction_to_pixel(d_sun, height)
    np.add.at(frame, (r, c), (sun_power * frac[r][:, None] / sa[r][:, None]).astype(np.float32))
    out = frame * np.float32(scale)
    return np.ascontiguousarray(np.maximum(out, 0.0), dtype=np.float32)
