"""The ``dkmpc`` command.

Each area registers its own subcommands (``add_commands(subparsers)`` in
``dkmpc.<area>.commands``); this module only wires them together and turns a
:class:`~dkmpc.errors.DkmpcError` into a one-line message and exit status 2.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from dkmpc import __version__
from dkmpc.errors import DkmpcError

#: Modules that define ``add_commands(subparsers)``, in help order.
COMMAND_MODULES = (
    "dkmpc.data.commands",
    "dkmpc.koopman.commands",
    "dkmpc.control.commands",
    "dkmpc.experiments.commands",
)


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser of ``dkmpc``."""
    parser = argparse.ArgumentParser(
        prog="dkmpc",
        description="Deep Koopman MPC for quadrotors: data, training, control, experiments.",
    )
    parser.add_argument("--version", action="version", version=f"dkmpc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name == name:  # that area has no commands (yet)
                continue
            raise
        module.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point. Every subcommand stores its handler as ``func(args) -> int``."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except DkmpcError as exc:
        print(f"dkmpc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dkmpc: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
