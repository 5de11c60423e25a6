"""The light-set store: the light sets of every frame, keyed by frame content, on disk.

Online samplers must see frames ``0 .. t`` in order before they can give frame ``t``'s lights.
:class:`SequenceLights` does that once: the first time frame ``t`` is asked for, it runs the
sampler over every frame up to ``t`` that is not already in the store, and it keeps the sampler
alive so that frame ``t + 1`` costs one step. Every frame's result goes to a :class:`LightStore`.

Keys
    Frame ``t``'s light set is a function of the pixels of frames ``0 .. t`` (online methods;
    all frames for offline ones) and of everything that decides what the sampler does with them.
    :func:`config_key` digests the latter: method, parameters, light budget, the source of every
    module that can change a light set (:func:`code_digest`: the whole package but its Mitsuba
    layer, reports, studies and command line), the versions of the libraries that compute
    (numpy, SciPy, OpenCV, numba, scikit-image, OpenEXR, Python) and the store format.
    :class:`SequenceKeys` chains it with the frames' content digests
    (:func:`~mi_tspenv.sequence.frame_digest`, blake2b of the float32 pixels):
    ``key(t) = blake2b(key(t - 1), digest(t))``, ``key(-1) = config_key``. So a byte-identical
    copy of a sequence anywhere (another folder, another machine) finds the same entries, a frame
    rewritten in place with the same size and time misses, and built-in generators' arguments
    (``turntable``'s ``source``) are covered because their frames differ.

Layout (portable: copy or share the folder; any process can read it while others write)
    ``ROOT/lights/<key[:2]>/<key>.npz``: one frame's :class:`~mi_tspenv.lights.LightSet`, labels
    and JSON info (stats, timings), and the key itself; ``ROOT/states/<key>.npz``: a checkpoint
    of an online sampler that has just seen the frame of that key (no pickle:
    :mod:`mi_tspenv.state`); ``ROOT/manifests/<id>.json``: the key manifest of a sequence of
    files (:func:`manifest_id`: configuration, paths, resolution), frame ``t`` -> its digest,
    key and file stat (size, time, change time), written by the sample pass, so that a render
    shard of frames ``A:B`` reads frames ``A .. B - 1`` only, not ``0 .. A - 1``
    (:class:`SequenceKeys`: a key is taken from it when the frame's own digest and the files
    of the frames before it are as recorded). Every file is written to a temporary name,
    fsynced and renamed, so two writers of one key (they write the same bytes) and readers
    never see a part; reading changes nothing (a store may be read-only).
    :meth:`LightStore.prune` removes the oldest files beyond a size bound
    (``$MI_TSPENV_CACHE_MAX_BYTES``, default 20 GiB, applied when a :class:`SequenceLights`
    closes); ``python -m mi_tspenv.cli.cache clear`` empties a store.

A damaged entry (unreadable, another key inside) is warned about, removed, recomputed and written
again. Checkpoints are written every :data:`CHECKPOINT_EVERY` sampler steps and when a
:class:`SequenceLights` closes (at the latest when the process exits), not every frame: at
2048x1024 a ``tsp`` state is about 100 MB.

Where the store is
    :func:`default_store_dir`: the folder set with :func:`use_store_dir` (the render loop does so
    for ``--cache-dir``), else ``$MI_TSPENV_CACHE``, else ``$XDG_CACHE_HOME/mi_tspenv``, else
    ``~/.cache/mi_tspenv``. A scene file's ``cache_dir`` is only honoured when it is ``none``
    (no disk store) or when ``$MI_TSPENV_TRUST_SCENE_CACHE=1``: a scene from elsewhere must not
    choose where this process reads and writes.

Python API (for a sampling pass and render shards)::

    from mi_tspenv.store import LightStore, SequenceLights
    seq = mi_tspenv.load_sequence("frames/f_%04d.exr")
    lights = SequenceLights(seq, "tsp", {}, store=LightStore("/shared/store"))
    for t in range(len(seq)):
        lights[t]                      # computed in order, stored; checkpoints every K frames
    lights.close()                     # final checkpoint, size bound
    # elsewhere, later, any process: lights[t] reads the entry (keys need frames 0..t's pixels)
"""

from __future__ import annotations

import atexit
import hashlib
import io
import json
import os
import platform
import re
import shutil
import warnings
import weakref
from collections import OrderedDict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numpy as np

from .fileio import atomic_write_bytes, stale_temps
from .lights import FrameLights, LightSet
from .sequence import FrameIndexError, frame_digest

#: Environment variable naming the default store directory.
CACHE_ENV = "MI_TSPENV_CACHE"
#: Set to 1 to let scene files choose the store directory (``cache_dir``).
TRUST_SCENE_ENV = "MI_TSPENV_TRUST_SCENE_CACHE"
#: Environment variable with the store's size bound in bytes.
MAX_BYTES_ENV = "MI_TSPENV_CACHE_MAX_BYTES"
#: Size bound of a store unless ``$MI_TSPENV_CACHE_MAX_BYTES`` says otherwise.
DEFAULT_MAX_BYTES = 20 * 2**30
#: Store format; bump when the layout or an entry's content changes.
FORMAT = 2
#: Light-set budget meaning "as ``sample_sequence`` chooses": self-sized methods pick their own
#: count, the others follow ``tsp``'s count frame by frame.
AUTO = 0
#: The names of the store's own files (entries, checkpoints, manifests: 32 hex digits).
STORE_FILES = re.compile(r"[0-9a-f]{32}\.(?:npz|json)")
#: Key manifest format; bump when its content changes.
MANIFEST_FORMAT = 1
#: Sampler steps between two checkpoints.
CHECKPOINT_EVERY = 16
#: Distributions whose versions go into every key.
LIBRARIES = ("numpy", "scipy", "opencv-contrib-python-headless", "numba", "llvmlite",
             "scikit-image", "OpenEXR")

_STORE_DIRS: list[Path | None] = []


def default_store_dir() -> Path | None:
    """The store directory in effect (None: no disk store; see the module docstring)."""
    if _STORE_DIRS:
        return _STORE_DIRS[-1]
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(Path.home(), ".cache")
    return Path(base) / "mi_tspenv"


@contextmanager
def use_store_dir(path: str | os.PathLike | None) -> Iterator[None]:
    """Make ``path`` the default store directory inside the block (``None`` or ``"none"``: no
    disk store)."""
    value = None if path is None or str(path).lower() == "none" else Path(path)
    _STORE_DIRS.append(value)
    try:
        yield
    finally:
        _STORE_DIRS.pop()


def scene_store_dir(value: str) -> Path | None:
    """The store directory for an emitter's ``cache_dir`` property (see the module docstring)."""
    value = str(value or "").strip()
    if value.lower() == "none":
        return None
    if value and os.environ.get(TRUST_SCENE_ENV) == "1":
        return Path(value)
    if value:
        warnings.warn(f"tspenvmap: ignoring the scene's cache_dir {value!r} (set "
                      f"{TRUST_SCENE_ENV}=1 to allow scenes to choose it)", stacklevel=2)
    return default_store_dir()


# -- keys --------------------------------------------------------------------------------------


def _blake(*parts: str | bytes) -> str:
    h = hashlib.blake2b(digest_size=16)
    for p in parts:
        b = p.encode() if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h.hexdigest()


def chain_key(*parts: str) -> str:
    """The key that follows ``parts`` (a previous key and a frame digest, ...)."""
    return _blake(*parts)


def code_files() -> list[Path]:
    """The source files of every module that can change a light set.

    That is every ``.py`` file of the package except the Mitsuba layer (``render/``), the
    evaluation library (``report/``), the studies (``studies/``) and the command line (``cli/``).
    """
    root = Path(__file__).resolve().parent
    skip = {"render", "report", "studies", "cli"}
    return sorted(p for p in root.rglob("*.py")
                  if p.relative_to(root).parts[0] not in skip and p.name != "__main__.py")


@lru_cache(maxsize=1)
def code_digest() -> str:
    """Digest of :func:`code_files` (their paths in the package and their bytes)."""
    root = Path(__file__).resolve().parent
    return _blake(*(part for p in code_files()
                    for part in (str(p.relative_to(root)), p.read_bytes())))


@lru_cache(maxsize=1)
def library_versions() -> dict[str, str]:
    """Versions of the libraries that compute light sets (and of Python)."""
    out = {"python": platform.python_version()}
    for name in LIBRARIES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def config_key(method: str, params: dict | None = None, n_lights: int | None = AUTO) -> str:
    """Digest of everything but the frames that decides a method's light sets."""
    blob = {"format": FORMAT, "method": method, "n_lights": int(n_lights or AUTO),
            "params": [[k, repr(v)] for k, v in sorted((params or {}).items())],
            "code": code_digest(), "versions": library_versions()}
    return _blake(json.dumps(blob, sort_keys=True))


def file_stat(path: str | os.PathLike) -> list[int] | None:
    """``[size, mtime_ns, ctime_ns]`` of a file (None if it cannot be read): what a manifest
    records of a frame's file. The change time cannot be set back by a writer, so a file
    rewritten in place, even with its old size and modification time, no longer matches."""
    try:
        st = os.stat(path)
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns]


def manifest_id(config: str, seq) -> str | None:
    """Name of the key manifest of a sequence of files for one configuration (None for a
    sequence without one file per frame): the configuration, the frames' absolute paths and the
    resolution they are resampled to. Only a name: what it holds is checked against the files."""
    files = list(getattr(seq, "files", []) or [])
    if not files or len(files) != len(seq):
        return None
    res = getattr(seq, "resolution", None)
    return _blake(config, json.dumps({"files": [os.path.abspath(f) for f in files],
                                      "resolution": list(res) if res else None}))


class SequenceKeys:
    """The store key of every frame of a sequence for one configuration.

    Parameters
    ----------
    seq
        The sequence (anything with ``len`` and ``seq[t] -> frame``; a sequence of files has
        ``files``, one per frame).
    config
        :func:`config_key` of the method.
    offline
        Offline methods see the whole sequence: every key covers every frame.
    manifest
        :meth:`manifest_entries` of an earlier pass over the same files (:class:`LightStore`
        keeps them, see :meth:`LightStore.get_manifest`): frame ``t``'s key is taken from it,
        without reading frames ``0 .. t - 1``, when frame ``t``'s own digest matches the
        manifest's and the files of frames ``0 .. t`` (all frames, offline) have the size, time
        and change time the manifest recorded. Otherwise (or without a manifest) keys are
        chained from the digests of every frame before.

    Attributes
    ----------
    reads
        The frames read (digested) so far, in order.
    """

    def __init__(self, seq, config: str, offline: bool = False,
                 manifest: list[list] | None = None) -> None:
        self.seq = seq
        self.config = config
        self.offline = offline
        files = list(getattr(seq, "files", []) or [])
        self._files = files if len(files) == len(seq) else []
        self._manifest = manifest if self._files else None
        self._digests: dict[int, str] = {}
        self._stats: dict[int, list[int] | None] = {}
        self._keys: dict[int, str] = {}
        self._unchanged = 0  # frames 0 .. _unchanged - 1: files as the manifest recorded
        self._bad = len(seq)  # the first frame read whose digest differs from the manifest's
        self.reads: list[int] = []

    def digest(self, t: int) -> str:
        """Content digest of frame ``t`` (read once)."""
        if t not in self._digests:
            if self._files:
                self._stats[t] = file_stat(self._files[t])  # before the read: a change after
            self._digests[t] = frame_digest(self.seq[t])   # it shows as a stale stat
            self.reads.append(t)
            m = self._manifest
            if m is not None and t < len(m) and m[t][0] != self._digests[t]:
                self._bad = min(self._bad, t)
        return self._digests[t]

    def _files_unchanged(self, upto: int) -> bool:
        """Whether the files of frames ``0 .. upto`` are as the manifest recorded."""
        m = self._manifest
        while self._unchanged <= upto:
            i = self._unchanged
            if i >= len(m) or file_stat(self._files[i]) != m[i][2]:
                return False
            self._unchanged += 1
        return True

    def _from_manifest(self, t: int) -> str | None:
        """Frame ``t``'s key from the manifest if it holds for the frames as they are now."""
        m = self._manifest
        if m is None or t >= len(m) or t >= self._bad:
            return None
        if not self._files_unchanged(len(self.seq) - 1 if self.offline else t):
            return None
        if self.digest(t) != m[t][0] or t >= self._bad:
            return None
        return m[t][1]

    def key(self, t: int) -> str:
        """Key of frame ``t``'s light set."""
        if not 0 <= t < len(self.seq):
            raise FrameIndexError(f"frame {t} is outside the sequence (0..{len(self.seq) - 1})")
        if t in self._keys:
            return self._keys[t]
        trusted = self._from_manifest(t)
        if trusted is not None:
            self._keys[t] = trusted
        elif self.offline:
            whole = _blake(self.config, *(self.digest(i) for i in range(len(self.seq))))
            self._keys[t] = _blake(whole, str(t))
        else:
            self._chain_to(t)
        return self._keys[t]

    def _chain_to(self, t: int) -> None:
        """Chain the keys up to ``t`` from the latest frame before it whose key is known (or
        held by the manifest)."""
        i = t - 1
        while i >= 0 and i not in self._keys:
            trusted = self._from_manifest(i)
            if trusted is not None:
                self._keys[i] = trusted
                break
            i -= 1
        prev = self._keys[i] if i >= 0 else self.config
        for j in range(i + 1, t + 1):
            prev = self._keys[j] = chain_key(prev, self.digest(j))

    def manifest_entries(self, stop: int) -> list[list]:
        """``[digest, key, file stat]`` of frames ``0 .. stop - 1`` (for
        :meth:`LightStore.put_manifest`); frames still vouched for by the manifest are not
        read. Empty for a sequence without one file per frame."""
        if not self._files:
            return []
        out = []
        for t in range(stop):
            m = self._manifest
            if (t not in self._digests and m is not None and t < len(m) and t < self._bad
                    and self._files_unchanged(len(self.seq) - 1 if self.offline else t)):
                out.append(list(m[t]))
                continue
            key = self.key(t)
            out.append([self.digest(t), key, self._stats.get(t)])
        return out


# -- the store ---------------------------------------------------------------------------------


class LightStore:
    """A content-keyed store of light sets and sampler checkpoints (see the module docstring).

    Parameters
    ----------
    root
        The store's folder (created on the first write).
    max_bytes
        Size bound for :meth:`prune` (None: ``$MI_TSPENV_CACHE_MAX_BYTES`` or
        :data:`DEFAULT_MAX_BYTES`).
    """

    def __init__(self, root: str | os.PathLike, max_bytes: int | None = None) -> None:
        self.root = Path(root)
        if max_bytes is None:
            max_bytes = int(os.environ.get(MAX_BYTES_ENV) or DEFAULT_MAX_BYTES)
        self.max_bytes = int(max_bytes)

    def __repr__(self) -> str:
        return f"LightStore({str(self.root)!r})"

    def entry_path(self, key: str) -> Path:
        """File of the light set of ``key``."""
        return self.root / "lights" / key[:2] / f"{key}.npz"

    def checkpoint_path(self, key: str) -> Path:
        """File of the sampler checkpoint taken after the frame of ``key``."""
        return self.root / "states" / f"{key}.npz"

    def has(self, key: str) -> bool:
        """Whether an entry of ``key`` is on disk (not whether it is readable)."""
        return self.entry_path(key).is_file()

    def get(self, key: str) -> FrameLights | None:
        """The light set of ``key``, or None. A damaged entry is warned about and removed."""
        path = self.entry_path(key)
        try:
            with np.load(path, allow_pickle=False) as data:
                if str(data["key"]) != key:
                    raise ValueError("it holds another key")
                lights = LightSet.from_npz_dict(data)
                labels = data["labels"] if "labels" in data.files else None
                info = json.loads(str(data["info"]))
        except FileNotFoundError:
            return None
        except Exception as e:  # noqa: BLE001 - a damaged entry is recomputed and rewritten
            warnings.warn(f"mi_tspenv store: recomputing the damaged entry {path} ({e})",
                          stacklevel=2)
            path.unlink(missing_ok=True)
            return None
        return FrameLights(lights, labels, info.get("stats", {}), info.get("timings_ms", {}))

    def put(self, key: str, res: FrameLights) -> None:
        """Store the light set of ``key`` (atomically)."""
        arrays = res.lights.to_npz_dict()
        if res.labels is not None:
            arrays["labels"] = np.asarray(res.labels, dtype=np.int32)
        info = {"stats": _jsonable(res.stats), "timings_ms": _jsonable(res.timings_ms)}
        arrays["info"] = np.array(json.dumps(info))
        arrays["key"] = np.array(key)
        buf = io.BytesIO()
        np.savez_compressed(buf, **arrays)
        atomic_write_bytes(self.entry_path(key), buf.getvalue())

    def save_checkpoint(self, key: str, sampler) -> bool:
        """Checkpoint an online sampler that has just seen the frame of ``key``.

        Returns False (and writes nothing) for a sampler whose state cannot be serialised.
        """
        from .state import StateError, save_state

        try:
            save_state(self.checkpoint_path(key), sampler, self._meta(key, sampler.method,
                                                                      sampler.params))
        except StateError as e:
            warnings.warn(f"mi_tspenv store: no checkpoint of {sampler.method} ({e})",
                          stacklevel=2)
            return False
        return True

    def has_checkpoint(self, key: str) -> bool:
        """Whether a checkpoint of ``key`` is on disk."""
        return self.checkpoint_path(key).is_file()

    def load_checkpoint(self, key: str, method: str, params: dict | None = None):
        """The :class:`~mi_tspenv.methods.OnlineSampler` checkpointed at ``key``, or None."""
        from .state import load_state

        return load_state(self.checkpoint_path(key), method, params,
                          self._meta(key, method, params))

    def drop_checkpoint(self, key: str) -> None:
        """Remove the checkpoint of ``key`` (when a later one supersedes it)."""
        self.checkpoint_path(key).unlink(missing_ok=True)

    @staticmethod
    def _meta(key: str, method: str, params: dict | None) -> dict:
        return {"key": key, "method": method,
                "params": [[k, repr(v)] for k, v in sorted((params or {}).items())]}

    def manifest_path(self, mid: str) -> Path:
        """File of the key manifest ``mid`` (:func:`manifest_id`)."""
        return self.root / "manifests" / f"{mid}.json"

    def get_manifest(self, mid: str) -> list[list] | None:
        """The entries (``[digest, key, [size, mtime_ns, ctime_ns] or None]`` per frame from
        frame 0) of manifest ``mid``, or None when absent or malformed (JSON, never code)."""
        try:
            data = json.loads(self.manifest_path(mid).read_text())
        except (OSError, ValueError):
            return None
        if not isinstance(data, dict) or data.get("format") != MANIFEST_FORMAT:
            return None
        entries = data.get("frames")
        if not isinstance(entries, list) or not all(map(_manifest_entry, entries)):
            return None
        return entries

    def put_manifest(self, mid: str, entries: list[list]) -> bool:
        """Record ``entries`` (frames ``0 .. len - 1``) as manifest ``mid``, keeping the stored
        entries of later frames when they follow from the same keys; False when the stored
        manifest already says all of it (nothing written)."""
        old = self.get_manifest(mid) or []
        n = len(entries)
        if n and len(old) > n and old[n - 1][1] == entries[-1][1]:
            entries = [*entries, *old[n:]]
        if old[:len(entries)] == entries and len(old) >= len(entries):
            return False
        text = json.dumps({"format": MANIFEST_FORMAT, "frames": entries})
        atomic_write_bytes(self.manifest_path(mid), text.encode())
        return True

    def _files(self) -> list[Path]:
        return [p for sub in ("lights", "states") if (self.root / sub).is_dir()
                for p in (self.root / sub).rglob("*.npz")]

    def size_bytes(self) -> int:
        """Bytes the store's entries and checkpoints take."""
        total = 0
        for p in self._files():
            try:
                total += p.stat().st_size
            except FileNotFoundError:
                pass
        return total

    def clean_litter(self) -> int:
        """Remove the temporary files that writers killed mid-write left among the store's
        entries, checkpoints and manifests (:func:`~mi_tspenv.fileio.stale_temps`: their
        process is gone, or another host's file is an hour old); returns how many. Writes in
        flight and files not named as the store names its own are left alone."""
        removed = 0
        for sub in ("lights", "states", "manifests"):
            top = self.root / sub
            if not top.is_dir():
                continue
            folders = [top, *(p for p in top.iterdir() if p.is_dir())] if sub == "lights" \
                else [top]
            for folder in folders:
                for p in stale_temps(folder, STORE_FILES):
                    try:
                        p.unlink()
                    except FileNotFoundError:
                        continue
                    removed += 1
        return removed

    def prune(self, max_bytes: int | None = None) -> int:
        """Remove the litter of killed writers (:meth:`clean_litter`), then the oldest files
        (by modification time) until the store holds at most ``max_bytes`` (default:
        :attr:`max_bytes`); returns the number of entries and checkpoints removed."""
        self.clean_litter()
        limit = self.max_bytes if max_bytes is None else int(max_bytes)
        files = []
        for p in self._files():
            try:
                st = p.stat()
            except FileNotFoundError:
                continue
            files.append((st.st_mtime_ns, st.st_size, p))
        total = sum(f[1] for f in files)
        removed = 0
        for _, size, p in sorted(files, key=lambda f: (f[0], str(f[2]))):
            if total <= limit:
                break
            p.unlink(missing_ok=True)
            total -= size
            removed += 1
        return removed

    def clear(self) -> None:
        """Remove every entry, checkpoint and key manifest (the store's own folders only)."""
        for sub in ("lights", "states", "manifests"):
            shutil.rmtree(self.root / sub, ignore_errors=True)


def _manifest_entry(e) -> bool:
    """Whether ``e`` is a well-formed manifest entry."""
    return (isinstance(e, list) and len(e) == 3 and all(isinstance(x, str) for x in e[:2])
            and (e[2] is None or (isinstance(e[2], list) and len(e[2]) == 3
                                  and all(type(x) is int for x in e[2]))))


def _jsonable(d: dict) -> dict:
    out = {}
    for k, v in (d or {}).items():
        if isinstance(v, np.generic):
            v = v.item()
        if isinstance(v, (int, float, str, bool)) or v is None:
            out[str(k)] = v
        elif isinstance(v, (list, tuple)) and all(isinstance(x, (int, float)) for x in v):
            out[str(k)] = list(v)
    return out


# -- light sets of a sequence ------------------------------------------------------------------


class SequenceLights:
    """The light sets of every frame of a sequence for one method, computed in order, stored.

    Parameters
    ----------
    seq
        The :class:`~mi_tspenv.sequence.EnvSequence`.
    method
        A method name of :func:`mi_tspenv.method_names` (not ``envmap``).
    params
        The method's parameters.
    n_lights
        Light budget per frame; :data:`AUTO` (0) or None: as :func:`mi_tspenv.sample_sequence`
        chooses (self-sized methods pick their count, the others follow ``tsp``'s).
    store
        Where to persist the frames (None: memory only).
    keep
        Number of recent frames kept in memory.
    checkpoint_every
        Sampler steps between checkpoints in the store (0: only at :meth:`close`).
    """

    def __init__(self, seq, method: str, params: dict | None = None, n_lights: int | None = AUTO,
                 store: LightStore | None = None, keep: int = 8,
                 checkpoint_every: int = CHECKPOINT_EVERY) -> None:
        from . import methods

        methods._load_methods()
        if method in methods.RENDER_ONLY:
            raise ValueError(f"method: {method!r} renders with Mitsuba's own plugin; "
                             "it has no light set")
        if method not in methods.ONLINE and method not in methods.OFFLINE:
            raise methods._unknown(method)
        self.method = method
        self.params = dict(params or {})
        self.n_lights = int(n_lights or AUTO)
        self.store = store
        self.offline = method not in methods.ONLINE
        self.config = config_key(method, self.params, self.n_lights)
        self._budget_source: Callable[[int], int] | None = None
        self._memory: OrderedDict[str, FrameLights] = OrderedDict()
        self._keep = max(1, int(keep))
        self.checkpoint_every = int(checkpoint_every)
        self._sampler = None
        self._next = 0
        self._since_checkpoint = 0
        self._checkpoint: str | None = None
        self._state_ok = True
        self._at = ""  # key of the last frame the sampler saw
        #: Number of sampler steps this object ran (frames computed, not read from the store).
        self.computed = 0
        self.bind(seq)
        _OPEN.add(self)

    def bind(self, seq) -> None:
        """Use ``seq`` from now on (its frames are digested again: content may have changed;
        the store's key manifest of its files, if any, saves reading frames before the ones
        asked for)."""
        self.seq = seq
        self.manifest_id = manifest_id(self.config, seq) if self.store is not None else None
        manifest = self.store.get_manifest(self.manifest_id) if self.manifest_id else None
        self.keys = SequenceKeys(seq, self.config, self.offline, manifest)
        self._budget_source = None  # tsp's counts of this sequence, looked up again

    def save_manifest(self, stop: int) -> bool:
        """Write the store's key manifest of frames ``0 .. stop - 1`` of this sequence (frame
        -> digest, key, file stat) so that a later process finds frame ``t``'s key reading frame
        ``t`` alone; False when there is nothing to write (no store, no files, up to date)."""
        if self.manifest_id is None:
            return False
        return self.store.put_manifest(self.manifest_id, self.keys.manifest_entries(stop))

    def __len__(self) -> int:
        return len(self.seq)

    def key(self, t: int) -> str:
        """Store key of frame ``t``'s light set."""
        return self.keys.key(t)

    def budget(self, t: int) -> int | None:
        """Light budget of frame ``t`` (None: the method's own choice)."""
        from . import methods

        if self.n_lights > 0:
            return self.n_lights
        if self.method in methods.SELF_SIZED:
            return None
        if self._budget_source is None:
            tsp = sequence_lights(self.seq, "tsp", {}, AUTO, self.store)
            self._budget_source = lambda i: methods.budget_from_tsp(tsp[i])
        return self._budget_source(t)

    def __getitem__(self, t: int) -> FrameLights:
        t = int(t)
        if not 0 <= t < len(self.seq):
            raise FrameIndexError(f"frame {t} is outside the sequence (0..{len(self.seq) - 1})")
        key = self.keys.key(t)
        if key in self._memory:
            self._memory.move_to_end(key)
            return self._memory[key]
        res = self.store.get(key) if self.store is not None else None
        if res is None:
            res = self._compute_all()[t] if self.offline else self._compute_to(t)
        self._remember(key, res)
        return res

    def _remember(self, key: str, res: FrameLights) -> None:
        self._memory[key] = res
        self._memory.move_to_end(key)
        while len(self._memory) > self._keep:
            self._memory.popitem(last=False)

    def _compute_all(self) -> list[FrameLights]:
        from .methods import sample_sequence

        budgets = [self.budget(t) for t in range(len(self.seq))]
        out = sample_sequence(self.seq, self.method,
                              n_lights=None if any(b is None for b in budgets) else budgets,
                              **self.params)
        self.computed += len(out)
        for t, res in enumerate(out):
            key = self.keys.key(t)
            if self.store is not None:
                self.store.put(key, res)
            self._remember(key, res)
        return out

    def _start(self, t: int) -> None:
        """Position the sampler after the latest frame before ``t`` it can start from."""
        from .methods import OnlineSampler

        if (self._sampler is not None and self._next <= t
                and (self._next == 0 or self._at == self.keys.key(self._next - 1))):
            return
        if self.store is not None:
            for i in range(t - 1, -1, -1):
                key = self.keys.key(i)
                if self.store.has_checkpoint(key):
                    sampler = self.store.load_checkpoint(key, self.method, self.params)
                    if sampler is not None:
                        self._sampler, self._next, self._at = sampler, i + 1, key
                        self._checkpoint, self._since_checkpoint = key, 0
                        return
        self._sampler, self._next, self._at = OnlineSampler(self.method, **self.params), 0, ""
        self._since_checkpoint = 0

    def _compute_to(self, t: int) -> FrameLights:
        self._start(t)
        res = None
        while self._next <= t:
            i = self._next
            key = self.keys.key(i)
            frame, budget = self.seq[i], self.budget(i)
            try:
                res = self._sampler.step(frame, n_lights=budget)
            except BaseException:
                self._sampler = None  # maybe half-updated: never checkpointed, never reused
                raise
            self.computed += 1
            self._next, self._at = i + 1, key
            self._since_checkpoint += 1
            if self.store is not None:
                if not self.store.has(key):
                    self.store.put(key, res)
                if self.checkpoint_every > 0 and self._since_checkpoint >= self.checkpoint_every:
                    self.checkpoint()
            if i != t:
                self._remember(key, res)
        return res

    def checkpoint(self) -> None:
        """Write the sampler's state to the store now (when it moved since the last one)."""
        if (self.store is None or self._sampler is None or self._since_checkpoint == 0
                or not self._state_ok or self.offline):
            return
        self._state_ok = self.store.save_checkpoint(self._at, self._sampler)
        if self._state_ok:
            if self._checkpoint not in (None, self._at):
                self.store.drop_checkpoint(self._checkpoint)
            self._checkpoint, self._since_checkpoint = self._at, 0

    def close(self) -> None:
        """Final checkpoint and the store's size bound (safe to call more than once)."""
        self.checkpoint()
        if self.store is not None and self.computed:
            self.store.prune()


_OPEN: weakref.WeakSet[SequenceLights] = weakref.WeakSet()


@atexit.register
def close_all() -> None:
    """:meth:`SequenceLights.close` every live provider (also run when the process exits)."""
    for provider in list(_OPEN):
        try:
            provider.close()
        except Exception as e:  # noqa: BLE001 - exit must not fail on a full disk
            warnings.warn(f"mi_tspenv store: {e}", stacklevel=1)


_PROVIDERS: dict[str, SequenceLights] = {}


def sequence_lights(seq, method: str, params: dict | None = None, n_lights: int | None = AUTO,
                    store: LightStore | str | os.PathLike | None = None) -> SequenceLights:
    """A process-wide shared :class:`SequenceLights` for a sequence and method.

    Parameters
    ----------
    seq
        The loaded sequence (shared between calls with the same name, length and resolution;
        its frames are digested again at each call).
    method, params, n_lights
        As for :class:`SequenceLights`.
    store
        A :class:`LightStore` or its folder (None: memory only).
    """
    if store is not None and not isinstance(store, LightStore):
        store = LightStore(store)
    memo = json.dumps([getattr(seq, "name", ""), len(seq), getattr(seq, "resolution", None),
                       config_key(method, params, n_lights),
                       str(store.root) if store is not None else None], default=str)
    provider = _PROVIDERS.get(memo)
    if provider is None:
        provider = _PROVIDERS[memo] = SequenceLights(seq, method, params, n_lights, store)
    else:
        provider.bind(seq)
    return provider
