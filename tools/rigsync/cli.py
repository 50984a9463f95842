"""The `rigsync` command line: one subcommand per module in rigsync.commands (each has add_parser(subparsers))."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import commands, outfiles


class DefaultsHelpFormatter(argparse.HelpFormatter):
    """Every option's help ends with its default, unless the help states it already or there is none."""

    def _get_help_string(self, action: argparse.Action) -> str:
        h = action.help or ""
        d = action.default
        if "%(default)" in h or "default" in h.lower() or d is None or d is False or d is argparse.SUPPRESS \
                or isinstance(action, (argparse._HelpAction, argparse._VersionAction)) or action.nargs == 0:
            return h
        return h + " (default: %(default)s)"


def version() -> str:
    """rigsync's version: the package's, and the git commit of the checkout it runs from, where there is one."""
    import os
    import subprocess
    from importlib import metadata
    try:
        v = metadata.version("rigsync")
    except metadata.PackageNotFoundError:
        v = "unknown"
    repo = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    if os.path.isdir(os.path.join(repo, ".git")) or os.path.isfile(os.path.join(repo, ".git")):
        try:
            r = subprocess.run(["git", "-C", repo, "describe", "--always", "--dirty"], capture_output=True,
                               text=True, timeout=5)
            if r.returncode == 0 and r.stdout.strip():
                v += f" (git {r.stdout.strip()})"
        except OSError:
            pass
    return f"rigsync {v}"


class RawEpilogHelpFormatter(DefaultsHelpFormatter, argparse.RawDescriptionHelpFormatter):
    """DefaultsHelpFormatter that keeps the description and epilog as written (examples)."""


def _formatters(parser: argparse.ArgumentParser) -> None:
    if not issubclass(parser.formatter_class, DefaultsHelpFormatter):
        parser.formatter_class = DefaultsHelpFormatter
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            for p in a.choices.values():
                _formatters(p)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of `only` when it names one (its module alone is imported: `rigsync web`
    on the box then loads neither numpy nor what the other commands need)."""
    parser = argparse.ArgumentParser(
        prog="rigsync",
        description="rigsync tools: simulate the rig, export, inspect, plot and calibrate rigsync LCM logs.")
    parser.add_argument("--version", action="version", version=version(), help="print the version and exit")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))
    for name in ([only] if only in names else names):
        mod = importlib.import_module(f"{commands.__name__}.{name}")
        if hasattr(mod, "add_parser"):
            mod.add_parser(sub)
    _formatters(parser)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser(argv[0] if argv else None)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return args.func(args) or 0
    except KeyboardInterrupt:
        print("rigsync: interrupted", file=sys.stderr)
        return 130
    except OSError as e:
        # a file the command could not open, read or write: named, with the reason, never a traceback
        print(f"rigsync {args.command}: error: {outfiles.describe(e) if e.errno else e}", file=sys.stderr)
        return 1
    except (ValueError, RuntimeError) as e:
        print(f"rigsync {args.command}: error: {e}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
