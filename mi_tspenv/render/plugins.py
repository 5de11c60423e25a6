"""Registration of this package's Mitsuba plugins, in every variant the user sets."""

from __future__ import annotations

import mitsuba as mi

from .variant import ensure_variant

_registered: set[str] = set()
_callback_added = False

#: Plugin names this package registers.
EMITTER = "tspenvmap"
INTEGRATOR = "manylights"


def register() -> None:
    """Register ``tspenvmap`` and ``manylights`` for the active variant (once per variant)."""
    variant = mi.variant()
    if variant is None or variant in _registered:
        return
    from .emitter import emitter_class
    from .integrator import integrator_class

    mi.register_emitter(EMITTER, emitter_class())
    mi.register_integrator(INTEGRATOR, integrator_class())
    _registered.add(variant)


def _on_variant_change(old: str | None, new: str | None) -> None:
    """Mitsuba's variant callback: register the plugins in the variant just set."""
    if new is not None:
        register()


def activate() -> str:
    """Make Mitsuba ready for this package: plugins in every variant, a variant that runs.

    Adds a Mitsuba variant callback (once) that registers the plugins whenever a variant is
    set, keeps the user's variant or selects one (:func:`~mi_tspenv.render.variant.
    ensure_variant`), and registers the plugins in it. ``mi_tspenv`` calls it when both it and
    ``mitsuba`` are imported, in either order.

    Returns
    -------
    str
        The active variant.
    """
    global _callback_added
    if not _callback_added:
        mi.detail.add_variant_callback(_on_variant_change)
        _callback_added = True
    variant = ensure_variant()
    register()
    return variant
