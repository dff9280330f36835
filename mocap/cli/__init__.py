"""The ``mocap`` command: one subcommand per module in this package.

Each ``mocap/cli/_<name>.py`` module defines ``register(subparsers)``, which adds its
subcommand(s) with ``set_defaults(func=...)``; ``func(args) -> int`` is the exit status.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence

# Subcommand modules, in help order. A module is listed here once it exists.
_MODULES = ("_calib", "_synth", "_train_color", "_background", "_run")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mocap", description="Real-time markerless motion capture on rpv_async."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in _MODULES:
        try:
            module = importlib.import_module(f"mocap.cli.{name}")
        except ModuleNotFoundError as exc:
            if exc.name == f"mocap.cli.{name}":
                continue  # not built yet
            raise
        module.register(sub)
    for sp in sub.choices.values():
        _plain_help(sp)
    return parser


def add_command(subparsers: argparse._SubParsersAction[argparse.ArgumentParser], name: str,
                help_text: str, doc: str | None) -> argparse.ArgumentParser:
    """Subcommand ``name``: ``help_text`` in the command list, and its module docstring
    ``doc`` as the ``--help`` description, line breaks kept."""
    return subparsers.add_parser(name, help=help_text, description=doc,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)


_ROLE = re.compile(r":[a-z]+:`(~?)([^`]+)`")


def plain_text(text: str | None) -> str | None:
    """reST markup of a docstring (````code````, ``:func:`x```, ``**bold**``) as plain
    terminal text: the subcommands' descriptions are their module docstrings."""
    if not text:
        return text
    text = _ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1) else m.group(2),
                     text)
    return text.replace("``", "").replace("**", "")


def _plain_help(parser: argparse.ArgumentParser) -> None:
    parser.description = plain_text(parser.description)
    parser.epilog = plain_text(parser.epilog)
    for action in parser._actions:  # argparse keeps no public list of them
        if isinstance(action.help, str):
            action.help = plain_text(action.help)
        if isinstance(action, argparse._SubParsersAction):
            for sp in action.choices.values():
                _plain_help(sp)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args))
    except (FileNotFoundError, ValueError) as exc:
        # Bad input gets a one-line message naming what is wrong, no traceback.
        print(f"mocap {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
