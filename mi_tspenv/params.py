"""Checking a method's parameters before the first frame, with one message naming the parameter.

A method's parameters come from the command line or a scene file as text (``k=v,k=v``), so
``n_superpixels=2.5``, ``track_splits=maybe`` or ``max_iter=-1`` would otherwise reach the
sampler, which takes them silently or fails frames later with an unrelated error.
:func:`check_method_params` compares every value with the type its method declares (the fields of
``tsp``'s parameter dataclasses, the annotations of the other methods' signatures): a ``bool``
must be a boolean, an ``int`` an integer >= 0, a ``float`` a finite number, a ``str`` a string,
``None`` only where the declaration allows it. Then it makes the sampler and runs it on two tiny
frames, so that values only the algorithm can judge (an unknown ``flow_preset``) fail now too.
"""

from __future__ import annotations

import dataclasses
import inspect
import math

import numpy as np


def declared_types(method: str) -> dict[str, str]:
    """Parameter name -> its declared type (annotation text) for a method."""
    from . import methods

    methods._load_methods()
    if method == "tsp":
        from .tsp.strata import StrataParams
        from .tsp.superpixels import SuperpixelParams

        return {f.name: str(f.type) for cls in (SuperpixelParams, StrataParams)
                for f in dataclasses.fields(cls)}
    impl = methods.ONLINE.get(method) or methods.OFFLINE.get(method)
    if impl is None:
        return {}
    sig = inspect.signature(impl.__init__ if isinstance(impl, type) else impl)
    return {name: str(p.annotation) for name, p in sig.parameters.items()
            if p.annotation is not inspect.Parameter.empty}


def parameter_names(method: str) -> list[str]:
    """Every parameter a method accepts (``params`` / ``--params`` keys), sorted."""
    from . import methods

    methods._load_methods()
    if method == "tsp":
        from .tsp.resolution import ResolutionParams
        from .tsp.strata import StrataParams
        from .tsp.superpixels import SuperpixelParams
        from .tsp.target import TargetParams

        return sorted(["preset", *(f.name for cls in (SuperpixelParams, StrataParams,
                                                       ResolutionParams, TargetParams)
                                   for f in dataclasses.fields(cls))])
    impl = methods.ONLINE.get(method) or methods.OFFLINE.get(method)
    if impl is None:
        return []
    sig = inspect.signature(impl.__init__ if isinstance(impl, type) else impl)
    skip = {"self", "frames", "n_lights"}
    return sorted(n for n, p in sig.parameters.items() if n not in skip
                  and p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY))


def _check_value(name: str, value, kind: str) -> None:
    words = {w.strip() for w in kind.replace("|", " ").replace(",", " ").split()}
    if value is None:
        if "None" not in words and "Optional" not in kind:
            raise ValueError(f"params: {name}: a value is required (got none)")
        return
    if "bool" in words and not {"int", "float", "str"} & words:
        if not isinstance(value, (bool, np.bool_)):
            raise ValueError(f"params: {name}: expected true or false, got {value!r}")
    elif "int" in words and "float" not in words:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)):
            raise ValueError(f"params: {name}: expected an integer, got {value!r}")
        if value < 0:
            raise ValueError(f"params: {name}: must be >= 0, got {value}")
    elif "float" in words:
        if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float,
                                                                          np.number)):
            raise ValueError(f"params: {name}: expected a number, got {value!r}")
        if not math.isfinite(float(value)):
            raise ValueError(f"params: {name}: must be finite, got {value}")
    elif words == {"str"} and not isinstance(value, str):
        raise ValueError(f"params: {name}: expected a name, got {value!r}")


def check_method_params(method: str, params: dict | None) -> None:
    """Refuse unknown parameters and values of the wrong type or range (see the module).

    Raises
    ------
    ValueError
        One line naming the parameter (``params: NAME: ...``); an unknown name is listed with
        every valid one.
    """
    from . import methods

    methods._load_methods()
    params = dict(params or {})
    names = parameter_names(method)
    unknown = sorted(set(params) - set(names))
    if unknown and (method in methods.ONLINE or method in methods.OFFLINE):
        valid = ", ".join(names) or "none"
        raise ValueError(f"params: {method}: unknown parameter(s) {', '.join(unknown)} "
                         f"(valid: {valid})")
    types = declared_types(method)
    for name, value in params.items():
        if name in types:
            _check_value(name, value, types[name])
    try:
        if method in methods.OFFLINE:
            inspect.signature(methods.OFFLINE[method]).bind([], **params)
            return
        sampler = methods.OnlineSampler(method, **params)
    except TypeError as e:
        raise ValueError(f"params: {e}") from None
    except ValueError as e:
        raise ValueError(e if str(e).startswith("params:") else f"params: {e}") from None
    budget = None if method in methods.SELF_SIZED else 2
    rng = np.random.default_rng(0)
    try:
        for _ in range(2):  # two different frames: the flow and the mapping run too
            sampler._impl.step(rng.random((4, 8, 3)).astype(np.float32), n_lights=budget)
    except Exception as e:  # noqa: BLE001 - any failure here is the parameters' doing
        raise ValueError(f"params: {method} cannot run with {params} "
                         f"({type(e).__name__}: {e})") from None
