"""Sampler state on disk without pickle: a JSON tree and plain numpy arrays in one ``.npz``.

An online sampler (``tsp`` or a baseline) is a graph of plain Python objects, dataclasses, dicts,
lists, tuples, Python and numpy scalars and numpy arrays. :func:`get_state` walks that graph
generically (so new fields of a sampler need no code here) into a JSON description
(``__tree__``) and numbered numeric arrays (``a0``, ``a1``, ...), all of which ``np.savez`` writes
and ``np.load(..., allow_pickle=False)`` reads back. :func:`from_state` rebuilds the sampler
*without running any code named by the file*: an object node may only name a class that is
defined in an already imported ``mi_tspenv`` module, it is made with ``object.__new__`` and its
``__dict__`` filled (no ``__init__``, ``__setstate__`` or ``__reduce__``); the top object must be
the method's registered class, with the attribute names of a freshly made sampler of the same
parameters; every array's dtype, shape and read-only flag must be those recorded in the tree; the
arrays must be numeric or boolean. Anything else is a :class:`StateError`.

Shared references (an array or object reachable twice) stay shared after a round trip, so a
restored sampler continues bit for bit as the original would have.

::

    state = get_state(sampler)                 # dict of arrays, e.g. np.savez(path, **state)
    sampler = from_state(state, "tsp", params)
    save_state(path, sampler, meta)            # atomic; meta (JSON) is checked on load
    sampler = load_state(path, "tsp", params, meta)   # None when absent, stale or invalid
"""

from __future__ import annotations

import io
import json
import os
import sys
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .fileio import atomic_write_bytes

#: Version of the tree layout; bump when it changes.
STATE_FORMAT = 1
#: Array dtype kinds a state may hold: bool, signed/unsigned int, float, complex.
ARRAY_KINDS = "biufc"
_PACKAGE = "mi_tspenv"


class StateError(ValueError):
    """A sampler state that cannot be written or that is not a valid state to read."""


# -- writing -----------------------------------------------------------------------------------


class _Encoder:
    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self._array_ids: dict[int, int] = {}
        self._object_ids: dict[int, int] = {}
        self._keep: list = []  # keeps encoded objects alive so their ids stay unique
        self._n_objects = 0

    def encode(self, obj, where: str):
        if obj is None or isinstance(obj, (bool, str)):
            return obj
        if isinstance(obj, np.ndarray):
            return self._array(obj, where)
        if isinstance(obj, np.generic):
            return {"np": self._array(np.asarray(obj), where)}
        if isinstance(obj, int):
            return {"int": str(obj)} if type(obj) is int else self._fail(obj, where)
        if isinstance(obj, float):
            return {"float": float.hex(obj)} if type(obj) is float else self._fail(obj, where)
        if type(obj) in (list, tuple, set, frozenset):
            items = obj if type(obj) in (list, tuple) else sorted(obj, key=repr)
            return {type(obj).__name__: [self.encode(x, f"{where}[{i}]")
                                         for i, x in enumerate(items)]}
        if type(obj) is dict:
            return {"dict": [[self.encode(k, f"{where} key"), self.encode(v, f"{where}[{k!r}]")]
                             for k, v in obj.items()]}
        return self._object(obj, where)

    def _array(self, a: np.ndarray, where: str) -> dict:
        if a.dtype.kind not in ARRAY_KINDS or a.dtype.fields is not None:
            raise StateError(f"state: {where} is an array of {a.dtype}, not numeric")
        n = self._array_ids.get(id(a))
        if n is None:
            n = self._array_ids[id(a)] = len(self.arrays)
            self.arrays[f"a{n}"] = a if a.flags.c_contiguous else a.copy(order="C")
            self._keep.append(a)
        return {"array": n, "dtype": a.dtype.str, "shape": list(a.shape),
                "readonly": not a.flags.writeable}

    def _object(self, obj, where: str) -> dict:
        cls = type(obj)
        if not _allowed_class(cls) or not hasattr(obj, "__dict__"):
            return self._fail(obj, where)
        n = self._object_ids.get(id(obj))
        if n is not None:
            return {"ref": n}
        n = self._object_ids[id(obj)] = self._n_objects
        self._n_objects += 1
        self._keep.append(obj)
        fields = [[k, self.encode(v, f"{where}.{k}")] for k, v in vars(obj).items()]
        return {"object": f"{cls.__module__}:{cls.__qualname__}", "id": n, "fields": fields}

    @staticmethod
    def _fail(obj, where: str):
        raise StateError(f"state: {where} is a {type(obj).__module__}.{type(obj).__qualname__}, "
                         "which a sampler state cannot hold")


def _allowed_class(cls: type) -> bool:
    """A plain Python class of this package (no exception, no C type, no metaclass tricks)."""
    mod = getattr(cls, "__module__", "") or ""
    return ((mod == _PACKAGE or mod.startswith(_PACKAGE + "."))
            and type(cls) is type and not issubclass(cls, BaseException)
            and "__slots__" not in vars(cls))


def get_state(sampler) -> dict[str, np.ndarray]:
    """The state of an :class:`~mi_tspenv.methods.OnlineSampler` as npz-ready arrays.

    Returns
    -------
    dict
        ``__tree__`` (a 0-d unicode array: the JSON tree) and ``a0``, ``a1``, ... (the arrays).

    Raises
    ------
    StateError
        When the sampler holds something other than the types listed in the module docstring.
    """
    enc = _Encoder()
    tree = {"format": STATE_FORMAT, "method": sampler.method,
            "root": enc.encode(sampler._impl, sampler.method)}
    return {"__tree__": np.array(json.dumps(tree)), **enc.arrays}


# -- reading -----------------------------------------------------------------------------------


class _Decoder:
    def __init__(self, arrays: Mapping[str, np.ndarray]) -> None:
        self.arrays = arrays
        self.objects: dict[int, object] = {}
        self.used: set[str] = set()

    def decode(self, node):
        if node is None or isinstance(node, (bool, str)):
            return node
        if not isinstance(node, dict) or len(node) == 0:
            raise StateError(f"state: unexpected node {str(node)[:60]!r}")
        if "array" in node:
            return self._array(node)
        (kind, value), *_ = node.items()
        if kind == "np" and len(node) == 1:
            a = self._array(value)
            if a.ndim != 0:
                raise StateError("state: a numpy scalar with a shape")
            return a[()]
        if kind == "int" and isinstance(value, str):
            return int(value)
        if kind == "float" and isinstance(value, str):
            return float.fromhex(value)
        if kind in ("list", "tuple", "set", "frozenset") and isinstance(value, list):
            items = [self.decode(x) for x in value]
            return {"list": list, "tuple": tuple, "set": set, "frozenset": frozenset}[kind](items)
        if kind == "dict" and isinstance(value, list):
            out = {}
            for pair in value:
                if not isinstance(pair, list) or len(pair) != 2:
                    raise StateError("state: a dict item is not a key-value pair")
                out[self.decode(pair[0])] = self.decode(pair[1])
            return out
        if kind == "ref" and len(node) == 1:
            if value not in self.objects:
                raise StateError(f"state: reference to unknown object {value!r}")
            return self.objects[value]
        if kind == "object":
            return self._object(node)
        raise StateError(f"state: unknown node kind {kind!r}")

    def _array(self, node: dict) -> np.ndarray:
        name = f"a{node.get('array')}"
        if name not in self.arrays:
            raise StateError(f"state: array {name} is missing")
        a = self.arrays[name]
        if (a.dtype.kind not in ARRAY_KINDS or a.dtype.str != node.get("dtype")
                or list(a.shape) != node.get("shape")):
            raise StateError(f"state: array {name} is {a.dtype.str} {list(a.shape)}, the tree "
                             f"says {node.get('dtype')} {node.get('shape')}")
        if node.get("readonly"):
            a.setflags(write=False)
        self.used.add(name)
        return a

    def _object(self, node: dict):
        cls = _resolve_class(node.get("object"))
        n = node.get("id")
        fields = node.get("fields")
        if not isinstance(n, int) or n in self.objects or not isinstance(fields, list):
            raise StateError("state: malformed object node")
        obj = object.__new__(cls)
        self.objects[n] = obj
        for item in fields:
            if (not isinstance(item, list) or len(item) != 2 or not isinstance(item[0], str)
                    or not item[0].isidentifier()):
                raise StateError(f"state: malformed field of {cls.__qualname__}")
            obj.__dict__[item[0]] = self.decode(item[1])
        return obj


def _resolve_class(name) -> type:
    """The class a node names: only from an already imported ``mi_tspenv`` module."""
    if not isinstance(name, str) or name.count(":") != 1:
        raise StateError(f"state: malformed class name {name!r}")
    mod_name, qualname = name.split(":")
    module = sys.modules.get(mod_name)
    if module is None or not (mod_name == _PACKAGE or mod_name.startswith(_PACKAGE + ".")):
        raise StateError(f"state: class {name!r} is not of a loaded {_PACKAGE} module")
    obj = module
    for part in qualname.split("."):
        if not part.isidentifier() or part.startswith("__"):
            raise StateError(f"state: malformed class name {name!r}")
        obj = getattr(obj, part, None)
    if not isinstance(obj, type) or not _allowed_class(obj) or obj.__module__ != mod_name:
        raise StateError(f"state: {name!r} is not a class a sampler state may hold")
    return obj


def from_state(state: Mapping[str, np.ndarray], method: str, params: dict | None = None):
    """Rebuild an :class:`~mi_tspenv.methods.OnlineSampler` from :func:`get_state`'s arrays.

    Parameters
    ----------
    state
        The arrays (e.g. an ``np.load(path, allow_pickle=False)`` result).
    method, params
        The sampler the state must be of (a state of another method is refused).

    Raises
    ------
    StateError
        When the state is malformed, of another method or of another sampler layout.
    """
    from .methods import ONLINE, OnlineSampler

    if "__tree__" not in state:
        raise StateError("state: no __tree__")
    tree_arr = state["__tree__"]
    if tree_arr.dtype.kind != "U" or tree_arr.ndim != 0:
        raise StateError("state: __tree__ is not a string")
    try:
        tree = json.loads(str(tree_arr))
    except ValueError as e:
        raise StateError(f"state: __tree__ is not JSON ({e})") from None
    if not isinstance(tree, dict) or tree.get("format") != STATE_FORMAT:
        raise StateError("state: unknown format")
    if tree.get("method") != method:
        raise StateError(f"state: of method {tree.get('method')!r}, not {method!r}")
    fresh = OnlineSampler(method, **(params or {}))
    arrays = {k: state[k] for k in state if k != "__tree__"}
    dec = _Decoder(arrays)
    impl = dec.decode(tree.get("root"))
    if type(impl) is not ONLINE[method]:
        raise StateError(f"state: the sampler is a {type(impl).__qualname__}, not "
                         f"{ONLINE[method].__qualname__}")
    if set(vars(impl)) != set(vars(fresh._impl)):
        raise StateError("state: the sampler's attributes differ from this version's "
                         f"({sorted(set(vars(impl)) ^ set(vars(fresh._impl)))})")
    if dec.used != set(arrays):
        raise StateError(f"state: arrays not in the tree ({sorted(set(arrays) - dec.used)})")
    fresh._impl = impl
    return fresh


# -- files -------------------------------------------------------------------------------------


def save_state(path: str | os.PathLike, sampler, meta: dict | None = None) -> int:
    """Write a sampler's state to ``path`` (uncompressed npz, atomic); returns its size in bytes.

    ``meta`` (JSON) is stored beside it and must match on :func:`load_state`.
    """
    arrays = get_state(sampler)
    arrays["__meta__"] = np.array(json.dumps(meta or {}, sort_keys=True, default=str))
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    data = buf.getvalue()
    atomic_write_bytes(path, data)
    return len(data)


def load_state(path: str | os.PathLike, method: str, params: dict | None = None,
               meta: dict | None = None):
    """The sampler saved by :func:`save_state`, or None when absent, stale or invalid.

    An invalid file (damaged, malformed, of another layout) is warned about and left alone.
    """
    path = Path(path)
    if not path.is_file():
        return None
    want = json.dumps(meta or {}, sort_keys=True, default=str)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        got = arrays.pop("__meta__", None)
        if got is None or got.dtype.kind != "U" or str(got) != want:
            return None
        return from_state(arrays, method, params)
    except Exception as e:  # noqa: BLE001 - any damage means: start over, nothing runs
        warnings.warn(f"mi_tspenv: ignoring sampler state {path} ({e})", stacklevel=2)
        return None


def states_equal(a, b) -> bool:
    """Whether two samplers' states are identical (same tree, same array bytes)."""
    sa, sb = get_state(a), get_state(b)
    if set(sa) != set(sb) or str(sa["__tree__"]) != str(sb["__tree__"]):
        return False
    return all(np.array_equal(sa[k], sb[k], equal_nan=sa[k].dtype.kind in "fc")
               for k in sa if k != "__tree__")


__all__ = ["StateError", "from_state", "get_state", "load_state", "save_state", "states_equal"]
