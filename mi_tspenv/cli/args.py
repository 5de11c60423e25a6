"""Argument handling shared by the command-line programs.

Bad input ends a program with exit status 2 and *one* line on stderr that names what was wrong
(``prog: error: ...``), never a traceback: :class:`Parser` raises :class:`UsageError` instead of
printing argparse's usage block, and :func:`run_main` turns that (and ``ValueError`` /
``FileNotFoundError`` from the library) into the message and the status.

Every :class:`Parser` has ``-v/--verbose`` and ``-q/--quiet`` and sets up Python ``logging``
when it parses: messages of the ``mi_tspenv`` loggers go to stderr as ``prog: message``, at
level INFO by default (progress and what a program is doing stay visible), DEBUG with ``-v``,
WARNING with ``-q`` (which also hides the progress bars). Run through ``mi-tspenv COMMAND``
(:func:`invoked_as`), a program calls itself ``mi-tspenv COMMAND`` in ``--help`` and errors.
"""

from __future__ import annotations

import argparse
import logging
import re
import sys
from collections.abc import Callable, Sequence

from ..render.options import parse_params, parse_resolution

__all__ = [
    "Parser",
    "UsageError",
    "configure_logging",
    "info_lines",
    "invoked_as",
    "only_output_flags",
    "non_negative_int",
    "parse_env_res",
    "parse_frames",
    "parse_params",
    "parse_seed",
    "parse_wxh",
    "positive_int",
    "program",
    "run_main",
    "typed",
]

#: The name ``mi-tspenv COMMAND`` gives the program it runs (see :func:`invoked_as`).
_INVOKED_AS: str | None = None


class UsageError(Exception):
    """Bad command-line input (exit status 2)."""


def invoked_as(name: str | None) -> None:
    """Make every program call itself ``name`` (``mi-tspenv render``) from now on; None: their
    own names again."""
    global _INVOKED_AS
    _INVOKED_AS = name


def program(default: str) -> str:
    """The program's name: :func:`invoked_as`'s, else ``default``."""
    return _INVOKED_AS or default


def configure_logging(prog: str, verbosity: int = 0) -> None:
    """Send the ``mi_tspenv`` loggers' messages to stderr as ``prog: message``.

    Parameters
    ----------
    prog
        The program's name.
    verbosity
        ``-1`` (``-q``): warnings and errors only; ``0``: also INFO (the default); ``1`` or
        more (``-v``): also DEBUG.
    """
    logger = logging.getLogger("mi_tspenv")
    for h in [h for h in logger.handlers if getattr(h, "_mi_tspenv_cli", False)]:
        logger.removeHandler(h)
    handler = logging.StreamHandler(sys.stderr)
    handler._mi_tspenv_cli = True  # type: ignore[attr-defined]
    handler.setFormatter(logging.Formatter(f"{prog}: %(message)s"))
    logger.addHandler(handler)
    logger.setLevel(logging.WARNING if verbosity < 0 else
                    logging.INFO if verbosity == 0 else logging.DEBUG)
    logger.propagate = False


def _add_output_flags(group) -> None:
    """``-v/--verbose`` and ``-q/--quiet``, the flags that only change what is printed."""
    group.add_argument("-v", "--verbose", action="count", default=0,
                       help="more messages (-v: debug)")
    group.add_argument("-q", "--quiet", action="store_true",
                       help="warnings and errors only, no progress bar")


def only_output_flags(argv: Sequence[str]) -> bool:
    """Whether ``argv`` holds nothing but ``-v/--verbose`` and ``-q/--quiet``, in any spelling
    argparse takes (``-vvv``, ``-qv``, ``--verb``; none at all counts too).

    Parameters
    ----------
    argv
        The arguments, without the program name.

    Returns
    -------
    bool
        True when every argument is an output flag.
    """
    parser = argparse.ArgumentParser(add_help=False, exit_on_error=False)
    _add_output_flags(parser)
    try:
        _, rest = parser.parse_known_args(list(argv))
    except argparse.ArgumentError:  # e.g. -vx: an output flag glued to another
        return False
    return not rest


class Parser(argparse.ArgumentParser):
    """An ``ArgumentParser`` whose errors are one line (raised as :class:`UsageError`), with
    ``-v/--verbose`` and ``-q/--quiet``, which configure :func:`configure_logging` when the
    arguments are parsed (``args.quiet``, ``args.verbose``)."""

    def __init__(self, *args, **kwargs) -> None:
        if "prog" in kwargs:
            kwargs["prog"] = program(kwargs["prog"])
        kwargs.setdefault("conflict_handler", "resolve")
        super().__init__(*args, **kwargs)
        _add_output_flags(self.add_argument_group("output"))

    def parse_known_args(self, args=None, namespace=None):  # noqa: D102 - argparse API
        ns, rest = super().parse_known_args(args, namespace)
        configure_logging(self.prog, -1 if getattr(ns, "quiet", False)
                          else int(getattr(ns, "verbose", 0) or 0))
        return ns, rest

    def error(self, message: str):  # noqa: D401 - argparse API
        """Raise :class:`UsageError` (``--flag: what was wrong``) instead of printing the
        usage and exiting."""
        raise UsageError(_one_line(message))


def _one_line(message: str) -> str:
    """argparse's ``argument --x: ...`` as ``--x: ...``; an invalid choice as ``--x: unknown
    'v' (choose from a, b)``."""
    m = re.match(r"argument ([^:]+): (.*)$", message, re.S)
    if not m:
        return message
    flag, rest = m.group(1).split("/")[-1], m.group(2)
    c = re.match(r"invalid choice: (.*) \(choose from (.*)\)$", rest, re.S)
    if c:
        names = ", ".join(x.strip().strip("'") for x in c.group(2).split(","))
        rest = f"unknown {c.group(1)} (choose from {names})"
    return rest if rest.startswith(f"{flag}:") else f"{flag}: {rest}"


def info_lines(name: str) -> Callable[[str], None]:
    """A ``progress(line)`` callback of a study that logs each line at INFO on the logger
    ``mi_tspenv.cli.<name>`` (shown by default, hidden by ``-q``)."""
    logger = logging.getLogger(f"mi_tspenv.cli.{name}")
    return lambda line: logger.info("%s", line)


def typed(fn: Callable[..., object], *extra) -> Callable[[str], object]:
    """``fn(text, *extra)`` as an argparse ``type``: its :class:`UsageError` becomes argparse's
    error, so the message is the one ``fn`` wrote."""

    def convert(text: str):
        try:
            return fn(text, *extra)
        except UsageError as e:
            raise argparse.ArgumentTypeError(str(e)) from None

    convert.__name__ = getattr(fn, "__name__", "value")
    return convert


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


def parse_frames(text: str, name: str = "--frames") -> tuple[int, int | None, int]:
    """A frame range ``start:stop:step`` as Python slices write it, half-open: ``"A:B"``,
    ``"A:B:S"`` (every ``S``-th frame), ``"A:"`` or ``"A::S"`` (to the end), ``":B"``, or
    ``"N"`` (one frame). Returns ``(start, stop or None, step)``.

    Raises
    ------
    UsageError
        Naming ``name``, for anything else, a negative start, an empty range or a step < 1.
    """
    t = text.strip()
    parts = t.split(":")
    try:
        if len(parts) == 1:
            start = int(t)
            stop, step = start + 1, 1
        elif len(parts) in (2, 3):
            start = int(parts[0]) if parts[0].strip() else 0
            stop = int(parts[1]) if parts[1].strip() else None
            step = int(parts[2]) if len(parts) == 3 and parts[2].strip() else 1
        else:
            raise ValueError
    except ValueError:
        raise UsageError(f"{name}: expected A:B or A:B:S (half-open, every S-th frame), got "
                         f"{text!r}") from None
    if start < 0 or (stop is not None and stop <= start):
        raise UsageError(f"{name}: {text!r} is empty or negative (expected 0 <= A < B)")
    if step < 1:
        raise UsageError(f"{name}: the step of {text!r} must be >= 1")
    return start, stop, step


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


def tsp_params_arg(text: str | None, name: str) -> dict:
    """``k=v,...`` or a JSON object as checked ``tsp`` parameters: :class:`UsageError` naming
    the option for a bad name or value (a sampler is built from them to check)."""
    from ..methods import OnlineSampler

    try:
        params = parse_params(text, name)
    except ValueError as e:
        raise UsageError(str(e)) from None
    try:
        OnlineSampler("tsp", **params)
    except (TypeError, ValueError) as e:
        raise UsageError(f"{name}: {e}") from None
    return params


def run_main(prog: str, fn: Callable[[list[str]], int], argv: Sequence[str] | None) -> int:
    """Run ``fn(argv)``, mapping bad input to one stderr line and exit status 2.

    ``UsageError``, ``ValueError`` and ``FileNotFoundError`` are bad input, and so is a
    missing optional extra (:class:`~mi_tspenv.report.charts.MissingExtra`); a
    ``KeyboardInterrupt`` gives status 130.
    """
    argv = list(sys.argv[1:] if argv is None else argv)
    prog = program(prog)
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
