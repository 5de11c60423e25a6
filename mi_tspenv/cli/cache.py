"""``python -m mi_tspenv.cli.cache info|clear|prune``: the light-set store on disk.

::

    python -m mi_tspenv.cli.cache info  [--cache-dir DIR]    # entries, checkpoints, bytes
    python -m mi_tspenv.cli.cache clear [--cache-dir DIR]    # remove every entry and checkpoint
    python -m mi_tspenv.cli.cache prune --max-bytes N [--cache-dir DIR]   # oldest first

``DIR`` defaults to the store the renders use (``$MI_TSPENV_CACHE`` or ``~/.cache/mi_tspenv``).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from .args import Parser, UsageError, non_negative_int, run_main

PROG = "cache"


def build_parser() -> Parser:
    """The argument parser."""
    p = Parser(prog=PROG, description="Inspect, clear or bound the light-set store.")
    p.add_argument("action", choices=("info", "clear", "prune"))
    p.add_argument("--cache-dir", help="the store folder (default: the renders' store)")
    p.add_argument("--max-bytes", help="prune: the size bound in bytes")
    return p


def _main(argv: list[str]) -> int:
    from ..store import LightStore, default_store_dir

    args = build_parser().parse_args(argv)
    root = Path(args.cache_dir) if args.cache_dir else default_store_dir()
    if root is None:
        raise UsageError("--cache-dir: no store is in use")
    if root.exists() and not root.is_dir():
        raise UsageError(f"--cache-dir: {root} is not a folder")
    store = LightStore(root)
    if args.action == "prune":
        if args.max_bytes is None:
            raise UsageError("--max-bytes: prune needs a size bound")
        removed = store.prune(non_negative_int(args.max_bytes, "--max-bytes"))
        print(f"{PROG}: removed {removed} files; {store.size_bytes()} bytes left in {root}")
    elif args.action == "clear":
        store.clear()
        print(f"{PROG}: cleared {root}")
    else:
        n_lights = sum(1 for _ in (root / "lights").rglob("*.npz")) if root.is_dir() else 0
        n_states = sum(1 for _ in (root / "states").glob("*.npz")) if root.is_dir() else 0
        print(f"{PROG}: {root}: {n_lights} light sets, {n_states} checkpoints, "
              f"{store.size_bytes()} bytes (bound {store.max_bytes})")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: exit status 0, or 2 with one line on stderr for bad input."""
    return run_main(PROG, _main, argv)


if __name__ == "__main__":
    sys.exit(main())
