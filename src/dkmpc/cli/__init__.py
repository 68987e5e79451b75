"""The ``dkmpc`` command: every subcommand's argument parsing, in this package only.

Each module registers its subcommands (``add_commands(subparsers)``) and keeps
the handlers thin: parse and validate the arguments, claim the outputs
(:mod:`dkmpc.cli.outputs`), call the domain packages, print. :func:`main` turns
every :class:`~dkmpc.errors.DkmpcError` and every bad argument into one line on
stderr and exit status 2, a closed output pipe into a quiet exit, and any other
error into one line and a hint to rerun with ``--debug`` (which shows the
traceback).
"""

from __future__ import annotations

import argparse
import os
import sys

from dkmpc.errors import DkmpcError
from dkmpc.fileio import close_run_folders
from dkmpc.version import __version__


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line: ``dkmpc train: error: argument --hidden: ...``."""

    def error(self, message: str):  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser of ``dkmpc``."""
    from dkmpc.cli import ablation, control, data, experiments, export, learning, model, realflight

    parser = Parser(
        prog="dkmpc",
        description="Deep Koopman MPC for quadrotors: data, training, control, experiments.",
    )
    parser.add_argument("--version", action="version", version=f"dkmpc {__version__}")
    parser.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    sub.required = True
    for module in (data, model, control, experiments, learning, ablation, realflight, export):
        module.add_commands(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point. Every subcommand stores its handler as ``func(args) -> int``."""
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # argparse's own exits: --help, --version, a bad argument
        return int(exc.code or 0) if not isinstance(exc.code, str) else 2
    try:
        return int(args.func(args) or 0)
    except DkmpcError as exc:
        print(f"dkmpc: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("dkmpc: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader went away (`dkmpc ... | head`): stop quietly, and keep Python from complaining at exit
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, sys.stdout.fileno())
        except (OSError, ValueError):
            pass
        return 0
    except Exception as exc:
        if args.debug:
            raise
        print(
            f"dkmpc: error: unexpected {type(exc).__name__}: {exc} (rerun with 'dkmpc --debug ...' for the traceback)",
            file=sys.stderr,
        )
        return 1
    finally:
        close_run_folders()  # the output folder's manifest and lock, whatever the outcome


if __name__ == "__main__":
    sys.exit(main())
