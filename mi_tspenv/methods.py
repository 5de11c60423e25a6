"""The method registry: each method's facts, once, and the two entry points every caller uses.

:data:`METHODS` holds what every part of the package needs to know about a method (its kind,
how it is budgeted, its label and colour in reports); :func:`names` and :func:`info` read it,
and studies, charts, pictures and command lines use nothing else. The implementations register
themselves under a declared name: a class with ``step(frame, n_lights=None) -> FrameLights``
(online: it sees the current frame and remembers what it needs of the previous ones), with
:func:`register_online`, or a function ``run(frames, n_lights=None, **params) ->
list[FrameLights]`` that needs the whole sequence (offline), with :func:`register_offline`.
``n_lights`` is the light budget: an int, or for :func:`sample_sequence` also a per-frame list;
methods that choose their own count (``tsp``) treat it as a cap.

A new method is a row of :data:`METHODS` and a decorated class or function (in ``baselines/``,
imported by ``baselines/__init__.py``).
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from .lights import FrameLights
from .sequence import EnvSequence, clean_frame
from .sphere import check_frame

#: A method that sees one frame at a time and remembers what it needs of earlier ones.
ONLINE_KIND = "online"
#: A method that needs the whole sequence.
OFFLINE_KIND = "offline"
#: A method that renders with Mitsuba's own plugin and has no light set.
RENDER_KIND = "render"
#: The kinds of methods that make light sets.
LIGHTSET_KINDS = (ONLINE_KIND, OFFLINE_KIND)


@dataclass(frozen=True)
class Method:
    """The facts of a method.

    Attributes
    ----------
    name
        The name every interface uses (``--method``, the emitter's ``method``).
    kind
        ``online``, ``offline`` or ``render`` (no light set: Mitsuba's own ``envmap``).
    label
        Its name in charts, tables and the dashboard.
    short
        Its column title in pictures (drawn at the film's size, so short).
    colour
        Its colour in every chart (``#rrggbb``).
    self_sized
        Whether it chooses its own light count; the others follow ``tsp``'s count frame by
        frame unless given a budget, as in the paper's comparisons (:func:`budget_from_tsp`).
    sequence
        One of the paper's *sequence* sampling methods (Section 4: q2-tree and STS, built for
        temporal coherence), the rivals of ``tsp``'s flicker target (issue 10).
    """

    name: str
    kind: str
    label: str
    short: str
    colour: str
    self_sized: bool = False
    sequence: bool = False


#: Every method, in the order of tables and legends (the paper's first).
METHODS: dict[str, Method] = {m.name: m for m in (
    Method("tsp", ONLINE_KIND, "tsp (lights)", "tsp", "#d62728", self_sized=True),
    Method("mediancut", ONLINE_KIND, "median cut", "mediancut", "#2ca02c"),
    Method("sis", ONLINE_KIND, "structured IS", "SIS", "#1f77b4"),
    Method("hsw", ONLINE_KIND, "HSW", "HSW", "#9467bd"),
    Method("q2tree", ONLINE_KIND, "q2-tree", "q2tree", "#8c564b", sequence=True),
    Method("sts", OFFLINE_KIND, "STS", "STS", "#e377c2", sequence=True),
    Method("envmap", RENDER_KIND, "envmap", "envmap", "#17becf"),
)}

#: Online method name -> class (filled by :func:`register_online`).
ONLINE: dict[str, type] = {}
#: Offline method name -> function over the whole sequence (filled by :func:`register_offline`).
OFFLINE: dict[str, Callable[..., list[FrameLights]]] = {}
#: Methods that render with Mitsuba's own plugin and have no light set.
RENDER_ONLY = tuple(m.name for m in METHODS.values() if m.kind == RENDER_KIND)
#: Methods whose light count is their own choice; the others follow ``tsp``'s count by default.
SELF_SIZED = tuple(m.name for m in METHODS.values() if m.self_sized)

_MODULES = ("mi_tspenv.tsp.sampler", "mi_tspenv.baselines")


def names(kinds: str | Iterable[str] | None = None) -> tuple[str, ...]:
    """Method names of the given kind(s) (all by default), in :data:`METHODS` order.

    Parameters
    ----------
    kinds
        ``online``, ``offline``, ``render``, several of them, or None for all.
    """
    if kinds is None:
        return tuple(METHODS)
    wanted = {kinds} if isinstance(kinds, str) else set(kinds)
    return tuple(m.name for m in METHODS.values() if m.kind in wanted)


def info(name: str) -> Method:
    """The facts of method ``name``.

    Raises
    ------
    ValueError
        For an unknown name (the message lists the known ones).
    """
    try:
        return METHODS[name]
    except KeyError:
        raise ValueError(f"method: unknown {name!r} (choose from {', '.join(METHODS)})") from None


def budget_from_tsp(res: FrameLights) -> int:
    """The budget a method that follows ``tsp``'s count gets for a frame ``tsp`` sampled: its
    light count (at least 1: on a black frame ``tsp`` has none, and every method gives none)."""
    return max(1, len(res.lights))


def _declared(name: str, kind: str) -> None:
    if name not in METHODS or METHODS[name].kind != kind:
        raise ValueError(f"method {name!r}: declare it in mi_tspenv.methods.METHODS as {kind}")


def register_online(name: str):
    """Class decorator: register the implementation of the online method ``name``."""
    _declared(name, ONLINE_KIND)

    def deco(cls: type) -> type:
        ONLINE[name] = cls
        return cls

    return deco


def register_offline(name: str):
    """Function decorator: register the implementation of the offline method ``name``."""
    _declared(name, OFFLINE_KIND)

    def deco(fn: Callable[..., list[FrameLights]]) -> Callable[..., list[FrameLights]]:
        OFFLINE[name] = fn
        return fn

    return deco


def _load_methods() -> None:
    for mod in _MODULES:
        importlib.import_module(mod)


def method_names() -> list[str]:
    """Every method name: online, offline and render-only."""
    _load_methods()
    return sorted(ONLINE) + sorted(OFFLINE) + list(RENDER_ONLY)


def _unknown(method: str) -> ValueError:
    return ValueError(f"method: unknown {method!r} (choose from {', '.join(method_names())})")


class OnlineSampler:
    """An online sampler: feed it frames in order, get one :class:`FrameLights` per frame.

    Parameters
    ----------
    method
        An online method name (``tsp``, ``mediancut``, ``sis``, ``hsw``, ``q2tree``).
    **params
        The method's parameters (see its class).

    Notes
    -----
    Frames are validated (``(H, 2H, 3)``) and cleaned: NaN, infinite and negative radiance
    becomes 0, and the number of such pixels is reported as ``stats["bad_pixels"]``.
    """

    def __init__(self, method: str = "tsp", **params) -> None:
        _load_methods()
        if method not in ONLINE:
            if method in OFFLINE:
                raise ValueError(f"method: {method!r} is offline; use sample_sequence()")
            raise _unknown(method)
        self.method = method
        self.params = dict(params)
        self._impl = ONLINE[method](**params)

    def step(self, frame: np.ndarray, n_lights: int | None = None) -> FrameLights:
        """Sample the next frame of the sequence.

        Parameters
        ----------
        frame
            ``(H, 2H, 3)`` linear RGB radiance.
        n_lights
            Light budget for this frame (None: the method's own default or choice).
        """
        frame, n_bad = clean_frame(check_frame(frame))
        t0 = time.perf_counter()
        res = self._impl.step(frame, n_lights=n_lights)
        res.timings_ms.setdefault("total", (time.perf_counter() - t0) * 1e3)
        res.stats["bad_pixels"] = n_bad
        res.stats["n_lights"] = len(res.lights)
        return res


def sample_sequence(
    seq: Sequence[np.ndarray],
    method: str = "tsp",
    n_lights: int | Sequence[int] | None = None,
    progress: Callable[[int, int], None] | None = None,
    **params,
) -> list[FrameLights]:
    """Sample every frame of a sequence with any method, online or offline.

    Parameters
    ----------
    seq
        An :class:`~mi_tspenv.sequence.EnvSequence` or a list of frames.
    method
        A method name of :func:`method_names` (not ``envmap``, which has no light set).
    n_lights
        The light budget: an int for every frame, a per-frame list, or None. With None, methods
        that do not choose their own count use the count ``tsp`` (with default parameters)
        chooses for each frame, as in the paper's comparisons.
    progress
        Called as ``progress(done, total)`` after each frame.
    **params
        The method's parameters.

    Returns
    -------
    list of FrameLights
        One per frame.
    """
    _load_methods()
    if method in RENDER_ONLY:
        raise ValueError(f"method: {method!r} renders with Mitsuba's own plugin; it has no lights")
    if method not in ONLINE and method not in OFFLINE:
        raise _unknown(method)
    n = len(seq)
    budgets = _budgets(seq, method, n_lights, n)
    if method in OFFLINE:
        cleaned = [clean_frame(check_frame(seq[i])) for i in range(n)]
        out = OFFLINE[method]([c[0] for c in cleaned], n_lights=budgets, **params)
        for i, (res, (_, n_bad)) in enumerate(zip(out, cleaned, strict=True)):
            res.stats["bad_pixels"] = _bad_pixels(seq, i, n_bad)
            res.stats["n_lights"] = len(res.lights)
        if progress is not None:
            progress(n, n)
        return out
    sampler = OnlineSampler(method, **params)
    out = []
    for i in range(n):
        res = sampler.step(seq[i], n_lights=None if budgets is None else budgets[i])
        res.stats["bad_pixels"] = _bad_pixels(seq, i, res.stats["bad_pixels"])
        out.append(res)
        if progress is not None:
            progress(i + 1, n)
    return out


def _bad_pixels(seq, i: int, cleaned_here: int) -> int:
    """Frame ``i``'s cleaned pixels: an :class:`~mi_tspenv.sequence.EnvSequence` cleans its
    frames itself (and counts them); frames of a list are cleaned by the sampler."""
    return seq.bad_pixels(i) if isinstance(seq, EnvSequence) else cleaned_here


def _budgets(seq, method: str, n_lights, n: int) -> list[int] | None:
    if n_lights is None:
        if method in SELF_SIZED:
            return None
        return [budget_from_tsp(r) for r in sample_sequence(seq, "tsp")]
    if np.isscalar(n_lights):
        return [int(n_lights)] * n
    budgets = [int(b) for b in n_lights]
    if len(budgets) != n:
        raise ValueError(f"n_lights: {len(budgets)} budgets for {n} frames")
    return budgets
