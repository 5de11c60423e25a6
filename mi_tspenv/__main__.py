"""``mi-tspenv COMMAND [ARGS]`` and ``python -m mi_tspenv COMMAND [ARGS]``: one entry point
over the command-line programs of :mod:`mi_tspenv.cli` (``COMMAND --help`` for each one's
options; they are also ``python -m mi_tspenv.cli.<module>`` and ``scripts/*.py``)."""

from __future__ import annotations

import importlib
import sys
from collections.abc import Sequence

#: Command -> (module of mi_tspenv.cli, what it does).
COMMANDS = {
    "render": ("render_seq", "render an environment sequence on a scene (no arguments: the demo)"),
    "sample": ("sample_seq", "sample a sequence once into the light-set store, with pictures"),
    "evaluate": ("evaluate", "compare rendered runs with a reference (metrics, E(t))"),
    "dashboard": ("dashboard", "the self-contained HTML dashboard of a study or an evaluation"),
    "experiment": ("experiment", "the evaluation study (every method, budgets, references)"),
    "bench": ("bench", "speed per stage and per method"),
    "stability": ("stability", "every method on the stress sequences"),
    "sampler-study": ("sampler_study", "figures and tables of the tsp sampler"),
    "flicker": ("flicker", "the flicker study: E(t) of tsp and the coherent baselines"),
    "cache": ("cache", "inspect, clear or bound the light-set store"),
}
PROG = "mi-tspenv"


def usage() -> str:
    """The list of commands."""
    width = max(map(len, COMMANDS))
    lines = [f"usage: {PROG} COMMAND [ARGS]  ({PROG} COMMAND --help: its options)", "",
             "commands:"]
    lines += [f"  {name:<{width}}  {what}" for name, (_, what) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``COMMAND`` with the remaining arguments; returns its exit status (2 with one line
    on stderr for an unknown or missing command)."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"{PROG}: unknown command {name!r} (choose from {', '.join(COMMANDS)})",
              file=sys.stderr)
        return 2
    from .cli.args import invoked_as

    module = importlib.import_module(f"mi_tspenv.cli.{COMMANDS[name][0]}")
    invoked_as(f"{PROG} {name}")  # its --help and its errors say "mi-tspenv COMMAND"
    try:
        return module.main(rest)
    finally:
        invoked_as(None)


if __name__ == "__main__":
    sys.exit(main())
