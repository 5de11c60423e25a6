"""Files shipped with the package: the demo and study scenes.

In a checkout (and an editable install) they are the repository's ``scenes/``; a wheel carries
them as package data, ``mi_tspenv/scenes/`` (``setup.py`` copies them there), so an installed
package renders the demo from any folder.
"""

from __future__ import annotations

from pathlib import Path

_HERE = Path(__file__).resolve().parent


def scenes_dir() -> Path:
    """The folder of the shipped scenes (``grace_flame.xml``, ``spheres.xml``, ...)."""
    installed = _HERE / "scenes"
    return installed if installed.is_dir() else _HERE.parent / "scenes"
