"""mi-tspenv: temporally coherent online sampling of HDR environment sequences for Mitsuba 3.

The core (sequences, the samplers, metrics) is plain numpy and never imports Mitsuba. Mitsuba is
set up when it is imported too, in either order (before or after ``mi_tspenv``): the variant the
user set is kept (one is selected when none is: ``llvm_ad_rgb`` with a libLLVM >= 16, else
``scalar_rgb``), and the ``tspenvmap`` emitter and the ``manylights`` integrator are registered
in it and in every variant set later (:func:`mi_tspenv.render.plugins.activate`). The public API
is described in ``docs/interface.md``.
"""

from __future__ import annotations

# first: Dr.Jit reads DRJIT_LIBLLVM_PATH when it is imported (standard library only)
from .llvm import prepare_llvm_env  # isort: skip

prepare_llvm_env()

from . import metrics  # noqa: E402
from ._import_hook import call_when_imported  # noqa: E402
from .lights import FrameLights, LightSet  # noqa: E402
from .methods import OnlineSampler, method_names, sample_sequence  # noqa: E402
from .sequence import EnvSequence, load_sequence  # noqa: E402

__all__ = [
    "EnvSequence",
    "FrameLights",
    "LightSet",
    "OnlineSampler",
    "load_sequence",
    "method_names",
    "metrics",
    "render_sequence",
    "sample_sequence",
    "set_variant",
]

__version__ = "0.1.0"


def set_variant(name: str | None = None) -> str:
    """Select a Mitsuba variant; see :func:`mi_tspenv.render.variant.set_variant`."""
    from .render.variant import set_variant as select

    return select(name)


def render_sequence(scene: str, out: str, *, progress=None, **options) -> dict:
    """Render an environment sequence on a scene, one image per frame: the loop behind
    ``mi-tspenv render`` (imports Mitsuba; :mod:`mi_tspenv.render.loop`).

    The scene is loaded once and its ``tspenvmap`` emitter moved from frame to frame. Each
    frame is written to ``out`` as ``frame_%04d.exr`` (linear), ``.png`` (tone-mapped) and
    ``.json`` (written last: timings, light count, its key), with ``run.json`` holding every
    parameter. A rerun into the same folder skips the frames already complete; one with other
    parameters or after the input changed is refused (``ValueError``) unless
    ``overwrite=True``. Every option is checked before anything is written.

    Parameters
    ----------
    scene
        Scene XML with a ``tspenvmap`` emitter.
    out
        Output folder.
    progress
        Called as ``progress(done, total, info)`` after each frame (``info`` None for a frame
        already complete) and once as ``progress(0, total, None)``; the command line's text
        progress bar is ``mi_tspenv.cli.progress.Progress()``.
    **options
        Anything the scene should not decide, as :class:`~mi_tspenv.render.loop.RenderConfig`
        names it: ``sequence``, ``method`` (or ``"envmap"``), ``mode``, ``integrator``,
        ``frames`` (``"A:B:S"``, a ``range`` or ``(start, stop[, step])``), ``resolution``,
        ``spp``, ``env_resolution`` (``(W, H)`` or ``"WxH"``), ``seed`` (an int or
        ``"frame"``), ``n_lights``, ``params`` (a dict), ``n_frames``, ``cache_dir``,
        ``max_depth``, ``exposure``, ``tonemap``, ``mp4``, ``fps``, ``overwrite``.

    Returns
    -------
    dict
        ``out``, ``rendered``, ``skipped``, ``frames`` (counts), ``wall_s`` and ``mp4`` (the
        video's path or None).

    Raises
    ------
    ValueError, FileNotFoundError
        On bad input (an unknown option names the valid ones), before anything is written.

    Examples
    --------
    >>> import mi_tspenv
    >>> res = mi_tspenv.render_sequence("scenes/spheres.xml", "out/room", sequence="room",
    ...                                 frames="0:30:2", resolution=(320, 240), spp=4)
    >>> res["rendered"]
    15
    """
    from .render import loop

    return loop.render_sequence(loop.config(scene, out, **options), progress=progress)


def _activate_mitsuba() -> None:
    from .render.plugins import activate

    activate()


call_when_imported("mitsuba", _activate_mitsuba)
