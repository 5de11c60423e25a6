"""Scene loading with overrides: the ``tspenvmap`` emitter's parameters, the integrator, the film
and the sampler, or the emitter swapped for Mitsuba's own ``envmap`` (the Monte Carlo peer).

The overrides are applied to the XML tree before Mitsuba parses it, so they work for any scene
that has a ``<emitter type="tspenvmap">``, whether its values are literals or ``$param``
references. Relative paths in the scene resolve against the scene file's folder.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import mitsuba as mi
import numpy as np

#: ``id`` given to the scene's ``tspenvmap`` emitter when it has none.
DEFAULT_EMITTER_ID = "env"

_TAGS = {bool: "boolean", int: "integer", float: "float", str: "string"}


@dataclass
class SceneOverrides:
    """What :func:`load_scene` changes in a scene file.

    Attributes
    ----------
    emitter
        ``tspenvmap`` properties to set (``filename``, ``method``, ``mode``, ``resolution``,
        ``n_lights``, ``params``, ``cache_dir``, ...); values are str, int, float or bool.
    integrator
        Integrator plugin name (``manylights``, ``direct``, ``path``, ...) or None to keep the
        scene's; ``integrator_props`` are its properties.
    resolution
        Film ``(width, height)`` or None.
    spp
        Samples per pixel or None.
    envmap
        Replace the ``tspenvmap`` emitter by Mitsuba's ``envmap`` (keeping its ``id``,
        ``to_world`` and ``scale``), reading this image file first.
    """

    emitter: dict = field(default_factory=dict)
    integrator: str | None = None
    integrator_props: dict = field(default_factory=dict)
    resolution: tuple[int, int] | None = None
    spp: int | None = None
    envmap: str | None = None


def _set_property(elem: ET.Element, name: str, value) -> None:
    """Set (replace or add) the property ``name`` of an XML plugin element."""
    for child in list(elem):
        if child.get("name") == name:
            elem.remove(child)
    tag = _TAGS.get(type(value), "string")
    text = ("true" if value else "false") if isinstance(value, bool) else str(value)
    elem.append(ET.Element(tag, {"name": name, "value": text}))


def tspenvmap_elements(root: ET.Element) -> list[ET.Element]:
    """The ``<emitter type="tspenvmap">`` elements of a scene tree."""
    return [e for e in root.iter("emitter") if e.get("type") == "tspenvmap"]


def prepare_xml(path: str | Path, overrides: SceneOverrides | None = None) -> tuple[str, str]:
    """The scene file's XML text with ``overrides`` applied.

    Returns
    -------
    xml : str
        The XML text.
    emitter_id : str
        The ``id`` of the (first) ``tspenvmap`` emitter, or of the ``envmap`` that replaced it.

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        When it is not XML or has no ``tspenvmap`` emitter.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"scene: {path}: no such file")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as e:
        raise ValueError(f"scene: {path}: not valid XML ({e})") from None
    ov = overrides or SceneOverrides()
    emitters = tspenvmap_elements(root)
    if not emitters:
        raise ValueError(f"scene: {path} has no <emitter type=\"tspenvmap\">")
    env = emitters[0]
    env_id = env.get("id") or DEFAULT_EMITTER_ID
    env.set("id", env_id)
    for key, value in ov.emitter.items():
        if value is not None:
            _set_property(env, key, value)
    if ov.envmap is not None:
        keep = [c for c in env if c.get("name") in ("to_world", "scale")]
        for child in list(env):
            env.remove(child)
        env.set("type", "envmap")
        env.append(ET.Element("string", {"name": "filename", "value": str(ov.envmap)}))
        env.extend(keep)
    if ov.integrator is not None:
        for old in root.findall("integrator"):
            root.remove(old)
        integ = ET.Element("integrator", {"type": ov.integrator})
        for key, value in ov.integrator_props.items():
            _set_property(integ, key, value)
        root.insert(0, integ)
    sensor = root.find("sensor")
    if sensor is not None and (ov.resolution is not None or ov.spp is not None):
        if ov.resolution is not None:
            film = sensor.find("film")
            if film is None:
                film = ET.SubElement(sensor, "film", {"type": "hdrfilm"})
            _set_property(film, "width", int(ov.resolution[0]))
            _set_property(film, "height", int(ov.resolution[1]))
        if ov.spp is not None:
            sampler = sensor.find("sampler")
            if sampler is None:
                sampler = ET.SubElement(sensor, "sampler", {"type": "independent"})
            _set_property(sampler, "sample_count", int(ov.spp))
    return ET.tostring(root, encoding="unicode"), env_id


def emitter_properties(path: str | Path, overrides: SceneOverrides | None = None,
                       **params) -> dict[str, str]:
    """The ``tspenvmap`` emitter's properties after overrides, ``$param`` references resolved.

    Parameters
    ----------
    path
        The scene XML.
    overrides
        See :class:`SceneOverrides` (``envmap`` is ignored here).
    **params
        ``$param`` values (as for :func:`load_scene`); the scene's ``<default>`` values otherwise.

    Returns
    -------
    dict
        Property name -> value text (``to_world`` and other nested elements are left out).
    """
    ov = overrides or SceneOverrides()
    xml, _ = prepare_xml(path, SceneOverrides(emitter=ov.emitter))
    root = ET.fromstring(xml)
    subst = _substituter(root, params)
    env = tspenvmap_elements(root)[0]
    return {c.get("name"): subst(c.get("value", "")) for c in env if c.get("value") is not None}


def _substituter(root: ET.Element, params: dict):
    """``$name`` -> value, from ``params`` or the scene's ``<default>`` elements."""
    values = {d.get("name"): d.get("value", "") for d in root.iter("default")}
    values.update({k: str(v) for k, v in params.items()})

    def subst(text: str) -> str:
        return re.sub(r"\$(\w+)", lambda m: values.get(m.group(1), m.group(0)), text)

    return subst


def integrator_type(path: str | Path, **params) -> str | None:
    """The plugin name of the scene file's integrator (``$param`` resolved), or None."""
    root = ET.parse(path).getroot()
    integ = root.find("integrator")
    if integ is None:
        return None
    return _substituter(root, params)(integ.get("type", ""))


def attach(scene) -> None:
    """Give every ``tspenvmap`` emitter of ``scene`` the scene's bounding sphere.

    Mitsuba does not call ``set_scene`` on Python emitters; the sphere sets the distance of the
    emitter's direction samples (their shadow rays' length in stock integrators).
    """
    from .emitter import is_tspenvmap

    for e in scene.emitters():
        if is_tspenvmap(e):
            e.set_scene(scene)


def load_scene(path: str | Path, overrides: SceneOverrides | None = None, **params):
    """Load a scene file with overrides.

    Parameters
    ----------
    path
        The scene XML.
    overrides
        See :class:`SceneOverrides`.
    **params
        Values for the scene's ``$param`` references (``mi.load_string`` keyword arguments).

    Returns
    -------
    scene : mitsuba.Scene
        The loaded scene (its ``tspenvmap`` emitters attached, see :func:`attach`).
    emitter_id : str
        The ``id`` of the environment emitter (``tspenvmap``, or ``envmap`` when swapped).

    Raises
    ------
    ValueError
        When Mitsuba cannot load the scene (the message is one line).
    """
    xml, env_id = prepare_xml(path, overrides)
    # Relative paths (meshes, textures, sequence files) resolve against the scene's folder; the
    # folder stays on Mitsuba's search path (the resolver has no way to remove one).
    mi.file_resolver().prepend(str(Path(path).resolve().parent))
    try:
        scene = mi.load_string(xml, **params)
    except RuntimeError as e:
        raise ValueError(f"scene: {path}: {load_error_message(e)}") from None
    attach(scene)
    return scene, env_id


def load_error_message(error: Exception) -> str:
    """One line from a Mitsuba loading error: the Python exception of a failing Python plugin
    (the last line of its traceback), else Mitsuba's message without its source location."""
    text = str(error)
    lines = [x.strip() for x in text.splitlines() if x.strip()]
    if "Traceback" in text and lines:
        return lines[-1]
    first = lines[0] if lines else type(error).__name__
    return re.sub(r"^\[[\w.]+:\d+\]\s*", "", first)


def envmap_data(frame: np.ndarray):
    """The ``data`` tensor of an ``envmap`` emitter showing ``frame``.

    ``envmap`` keeps its bitmap with columns copied around the seam, how many depends on the
    Mitsuba version (3.9: the last column before the first and the first after the last,
    ``(H, W + 2, 3)``); a tensor of another layout is taken as a map of another width, shifted
    and squeezed. The layout is read once from the installed plugin
    (:func:`envmap_padding`).
    """
    frame = np.asarray(frame, dtype=np.float32)
    before, after = envmap_padding(mi.variant())
    w = frame.shape[1]
    cols = np.concatenate([np.arange(w - before, w), np.arange(w), np.arange(after)]) % w
    return mi.TensorXf(np.ascontiguousarray(frame[:, cols]))


@cache
def envmap_padding(variant: str) -> tuple[int, int]:
    """Columns ``envmap`` adds before the first and after the last column of its bitmap.

    Read from the ``data`` of an ``envmap`` made from a ``4 x 2`` bitmap whose columns are
    ``1 .. 4``; ``variant`` keys the cache.

    Raises
    ------
    RuntimeError
        When the plugin's ``data`` is not the bitmap with copied columns.
    """
    probe = np.broadcast_to(np.arange(1, 5, dtype=np.float32)[None, :, None], (2, 4, 3))
    env = mi.load_dict({"type": "envmap", "bitmap": mi.Bitmap(np.ascontiguousarray(probe))})
    row = np.array(mi.traverse(env)["data"])[0, :, 0]
    before = int(np.argmax(row == 1.0))
    after = len(row) - before - 4
    cols = np.concatenate([np.arange(4 - before, 4), np.arange(4), np.arange(after)]) % 4
    if after < 0 or not np.array_equal(row, cols + 1.0):
        raise RuntimeError(f"envmap: unexpected layout of its data {row.tolist()}")
    return before, after
