"""The ``skillseq`` entry point: the argparse tree of every command, and one line per error.

Every command prints one line ``skillseq: error: ...`` and exits with status 2 on bad input, 1 when a robot
refuses or aborts a command or on an internal failure (``SKILLSEQ_DEBUG=1`` shows its traceback), and 130 on
an interrupt (see :mod:`skillseq.cli`).
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from skillseq.cli import cell, learning, planning, robot
from skillseq.errors import RobotError, SkillseqError

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 1
EXIT_INTERRUPTED = 130


class _UsageError(Exception):
    """argparse found a bad command line (its message is one line)."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors: ``skillseq: error: <message>`` (no usage block), status 2."""

    def error(self, message: str):  # noqa: D102 - argparse's hook
        raise _UsageError(f"{message} (see {self.prog} --help)")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``skillseq`` console script; returns the exit status."""
    parser = _parser()
    try:
        arguments = parser.parse_args(argv)
        if not hasattr(arguments, "run"):
            parser.print_help()
            return EXIT_BAD_INPUT
        return arguments.run(arguments) or 0
    except _UsageError as exc:
        return _fail(str(exc))
    except RobotError as exc:           # the robot refused or aborted: not the user's input, but no traceback either
        print(f"skillseq: error: {' '.join(str(exc).split())}", file=sys.stderr)
        return EXIT_INTERNAL
    except (SkillseqError, OSError) as exc:
        return _fail(_describe(exc))
    except KeyboardInterrupt:
        print("skillseq: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except Exception as exc:  # a bug: one line, not a traceback, unless asked for
        if os.environ.get("SKILLSEQ_DEBUG"):
            raise
        message = " ".join(str(exc).split())
        print(f"skillseq: internal error: {type(exc).__name__}: {message} (SKILLSEQ_DEBUG=1 shows the traceback)",
              file=sys.stderr)
        return EXIT_INTERNAL


def _fail(message: str) -> int:
    print(f"skillseq: error: {' '.join(message.split())}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _describe(exc: BaseException) -> str:
    """A one-line description; an OSError names its file and the system's reason."""
    if isinstance(exc, OSError) and not isinstance(exc, SkillseqError) and exc.strerror:
        names = " -> ".join(str(name) for name in (exc.filename, exc.filename2) if name is not None)
        return f"{names}: {exc.strerror}" if names else exc.strerror
    return str(exc)


def _parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="skillseq", description="Learn object-centric skills from demonstrations "
                     "and sequence them into tasks (TP-HSMM, modified Viterbi, Riemannian LQT).")
    from skillseq import __version__
    parser.add_argument("--version", action="version", version=f"skillseq {__version__}")
    commands = parser.add_subparsers(title="commands", metavar="COMMAND")

    cell.add_demo(commands)
    learning.add_learn(commands)
    cell.add_demos(commands)
    learning.add_compose(commands)
    planning.add_plan(commands)
    planning.add_select(commands)
    cell.add_run(commands)
    robot.add_record(commands)
    learning.add_show(commands)
    return parser
