"""Command-line interface: ``robocosim`` (also ``python -m orchestration``).

One subcommand per mode, each a module of this package: ``run`` (fixed-step co-simulation),
``adaptive`` (error-controlled steps), ``reference`` (the monolithic solution), ``build``,
``inspect``, ``export-ssp`` and ``study``. A flag that does not belong to the subcommand is
refused. Errors in the user's input are printed as one line naming the offending item, without a
traceback, and the exit status is non-zero (2 for bad input, 1 for a failed run, 128 + the
signal number for a run ended by a signal).
"""

from __future__ import annotations

import sys
from importlib import import_module

from orchestration.cli.common import Parser, end_collection_pause
from orchestration.errors import (
    FmuFileError,
    FormatUnavailable,
    InputError,
    OutputMoved,
    UsageError,
)
from plant_src.parameters import ParameterError

__all__ = ["build_parser", "main"]

#: each subcommand, in the order of ``robocosim --help``: (its module in this package, the function
#: of that module that registers it on the sub-parsers action)
_REGISTRARS = {
    "run": ("run", "add_parser"),
    "adaptive": ("adaptive", "add_parser"),
    "reference": ("reference", "add_parser"),
    "build": ("build", "add_parser"),
    "inspect": ("inspect", "add_parser"),
    "export-ssp": ("ssp", "add_parser"),
    "study": ("study", "add_study_parser"),
}
#: the subcommands' names
_COMMANDS = tuple(_REGISTRARS)

#: what ``robocosim --help`` says above the subcommands
DESCRIPTION = (
    "FMI co-simulation of the paper's robot plant and neural controller (or of any system of "
    "FMUs): fixed and adaptive steps, the monolithic reference, step-size studies. "
    "'robocosim COMMAND --help' gives the flags of a command."
)


def build_parser(only: str | None = None) -> Parser:
    """The parser of ``robocosim`` and its subcommands; ``only``: of that subcommand alone (a
    command line that starts with a command's name is parsed by that command's parser only, so
    the others' modules and flags are not built for it)."""
    from orchestration import __version__

    ap = Parser(prog="robocosim", description=DESCRIPTION)
    ap.add_argument("--version", action="version", version=f"robocosim {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", parser_class=Parser)
    for name in _COMMANDS if only is None else (only,):
        module, register = _REGISTRARS[name]
        getattr(import_module(f"orchestration.cli.{module}"), register)(sub)
    for p in sub.choices.values():  # each command's help line is its description too
        p.description = p.description or _help_of(sub, p.prog.split()[-1])
    ap.subcommands = sub.choices  # name: parser
    return ap


def _help_of(sub, name: str) -> str | None:
    """The help line the sub-parsers action ``sub`` shows for the command ``name``."""
    return next((a.help for a in sub._choices_actions if a.dest == name), None)


def _prog(argv: list[str]) -> str:
    """The prefix of an error line: ``robocosim COMMAND`` (argparse's form), or ``robocosim``
    before a command is known."""
    return f"robocosim {argv[0]}" if argv and argv[0] in _COMMANDS else "robocosim"


def _refuse_unknown(parser: Parser, command: str, unknown: list[str]) -> None:
    """Arguments the subcommand ``command`` does not take: a usage error naming them and the
    subcommands whose flags they are."""
    import shlex

    if len(parser.subcommands) < len(_COMMANDS):  # built for one command: the others' flags too
        parser = build_parser()
    # flags, not values such as -1 or -.5
    options = [a.partition("=")[0] for a in unknown if a[:1] == "-" and a[1:2] not in "0123456789."]
    if not options:
        raise UsageError(f"'robocosim {command}' takes no arguments {shlex.join(unknown)}")
    owners = [name for name, p in parser.subcommands.items() if any(_takes(p, o) for o in options)]
    where = f" (flags of: {', '.join(owners)})" if owners else ""
    raise UsageError(f"'robocosim {command}' takes no {', '.join(options)}{where}")


def _takes(parser: Parser, option: str) -> bool:
    """Whether ``parser`` takes ``option``: a flag of it, or the abbreviation of one only."""
    names = [s for action in parser._actions for s in action.option_strings]
    return option in names or sum(s.startswith(option) for s in names) == 1


def main(argv: list[str] | None = None) -> int:
    """Run the command line ``argv`` (default sys.argv[1:]: the program's, whose process ends
    next); the exit status."""
    try:
        return _command(sys.argv[1:] if argv is None else list(argv))
    finally:
        if argv is None:
            # the objects left are the interpreter's to free as the process ends: frozen, its
            # collections at exit do not walk them all again (most of a short run's teardown)
            import gc

            gc.freeze()


def _command(argv: list[str]) -> int:
    """:func:`main` of the command line ``argv``."""
    try:
        parser = build_parser(argv[0] if argv and argv[0] in _COMMANDS else None)
        args, unknown = parser.parse_known_args(argv)
        if args.command is None:  # a bare ``robocosim``: the usage and the commands
            parser.print_help(sys.stderr)
            return 2
        if unknown:
            _refuse_unknown(parser, args.command, unknown)
        if getattr(args, "format", None) not in (None, "csv"):  # csv: always written
            from orchestration.output.tables import check_format

            check_format(args.format)  # before the run: a missing package is bad input
        try:
            return args.func(args)
        finally:  # FMUs unpacked ahead that no instance took (the run ended before)
            if (unzip := sys.modules.get("orchestration.fmi.unzip")) is not None:
                unzip.discard_offers()
            end_collection_pause()
    except (ParameterError, UsageError, FmuFileError, InputError, FormatUnavailable) as exc:
        print(f"{_prog(argv)}: error: {exc}", file=sys.stderr)
        return 2
    except OutputMoved as exc:  # complete results, beside the target
        print(f"robocosim: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("robocosim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader left (``robocosim inspect ... | head``): quiet, as a tool killed by SIGPIPE;
        # stdout to /dev/null so that the interpreter's last flush does not complain either
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    except (RuntimeError, FloatingPointError, OSError) as exc:  # BuildError is a RuntimeError
        print(f"robocosim: run failed: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
