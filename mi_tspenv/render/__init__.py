"""The Mitsuba layer: the ``tspenvmap`` emitter, the ``manylights`` integrator, rendering."""

# Mitsuba first, before any module of this package: importing it runs mi_tspenv's set-up
# (variant, plugins), which imports the emitter and the integrator whole.
import mitsuba  # noqa: F401
