"""Argument handling shared by the command-line programs.

Bad input ends a program with exit status 2 and *one* line on stderr that names what was wrong
(``prog: error: ...``), never a traceback: :class:`Parser` raises :class:`UsageError` instead of
printing argparse's usage block, and :func:`run_main` turns that (and ``ValueError`` /
``FileNotFoundError`` from the library) into the message and the status.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from ..render.options import parse_params, parse_resolution

__all__ = [
    "Parser",
    "UsageError",
    "non_negative_int",
    "parse_env_res",
    "parse_frames",
    "parse_params",
    "parse_seed",
    "parse_wxh",
    "positive_int",
    "run_main",
]


class UsageError(Exception):
    """Bad command-line input (exit status 2)."""


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (raised as :class:`UsageError`)."""

    def error(self, message: str):  # noqa: D401 - argparse API
        """Raise :class:`UsageError` instead of printing the usage and exiting."""
        raise UsageError(message)


def parse_wxh(text: str, name: str = "--res") -> tuple[int, int]:
    """``"WxH"`` -> ``(W, H)``, raising :class:`UsageError` naming the option."""
    try:
        res = parse_resolution(text, name)
    except ValueError as e:
        raise UsageError(str(e)) from None
    if res is None:
        raise UsageError(f"{name}: expected WxH, got an empty value")
    return res


def parse_env_res(text: str, name: str = "--env-res") -> tuple[int, int]:
    """``"WxH"`` of a lat-long environment (W = 2 H), raising :class:`UsageError` naming it."""
    from ..sequence import check_resolution

    try:
        return check_resolution(parse_wxh(text, name))
    except ValueError as e:
        raise UsageError(f"{name}: {str(e).split(': ', 1)[-1]}") from None


def name_list(text: str | None, allowed: Sequence[str], flag: str) -> list[str]:
    """A comma-separated subset of ``allowed`` (all of it when ``text`` is empty), raising
    :class:`UsageError` naming ``flag`` for an unknown name."""
    if not text:
        return list(allowed)
    names = [x.strip() for x in text.split(",") if x.strip()]
    for n in names:
        if n not in allowed:
            raise UsageError(f"{flag}: unknown {n!r} (choose from {', '.join(allowed)})")
    return names


def parse_frames(text: str) -> tuple[int, int | None]:
    """``"A:B"`` (half-open), ``"A:"`` (to the end), ``":B"`` or ``"N"`` (one frame)."""
    t = text.strip()
    try:
        if ":" in t:
            a, b = t.split(":", 1)
            start = int(a) if a.strip() else 0
            stop = int(b) if b.strip() else None
        else:
            start = int(t)
            stop = start + 1
    except ValueError:
        raise UsageError(f"--frames: expected A:B (half-open), got {text!r}") from None
    if start < 0 or (stop is not None and stop <= start):
        raise UsageError(f"--frames: {text!r} is empty or negative (expected 0 <= A < B)")
    return start, stop


def parse_seed(text: str) -> int | str:
    """``"frame"`` or a non-negative integer."""
    if text.strip().lower() == "frame":
        return "frame"
    try:
        seed = int(text)
    except ValueError:
        raise UsageError(f"--seed: expected an integer or 'frame', got {text!r}") from None
    if seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {seed}")
    return seed


def positive_int(text: str, name: str) -> int:
    """A positive integer, raising :class:`UsageError` naming the option."""
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"{name}: expected a positive integer, got {text!r}") from None
    if value < 1:
        raise UsageError(f"{name}: must be >= 1, got {value}")
    return value


def non_negative_int(text: str, name: str) -> int:
    """An integer >= 0, raising :class:`UsageError` naming the option."""
    try:
        value = int(text)
    except ValueError:
        raise UsageError(f"{name}: expected an integer >= 0, got {text!r}") from None
    if value < 0:
        raise UsageError(f"{name}: must be >= 0, got {value}")
    return value


def run_main(prog: str, fn: Callable[[list[str]], int], argv: Sequence[str] | None) -> int:
    """Run ``fn(argv)``, mapping bad input to one stderr line and exit status 2.

    ``UsageError``, ``ValueError`` and ``FileNotFoundError`` are bad input, and so is a
    missing optional extra (:class:`~mi_tspenv.report.charts.MissingExtra`); a
    ``KeyboardInterrupt`` gives status 130.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        return int(fn(argv) or 0)
    except (UsageError, ValueError, FileNotFoundError) as e:
        msg = " ".join(str(e).split()) or type(e).__name__
        print(f"{prog}: error: {msg}", file=sys.stderr)
        return 2
    except ImportError as e:
        from ..report.charts import MissingExtra

        if not isinstance(e, MissingExtra):
            raise
        print(f"{prog}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{prog}: interrupted", file=sys.stderr)
        return 130
