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
    "sample_sequence",
    "set_variant",
]

__version__ = "0.1.0"


def set_variant(name: str | None = None) -> str:
    """Select a Mitsuba variant; see :func:`mi_tspenv.render.variant.set_variant`."""
    from .render.variant import set_variant as select

    return select(name)


def _activate_mitsuba() -> None:
    from .render.plugins import activate

    activate()


call_when_imported("mitsuba", _activate_mitsuba)
