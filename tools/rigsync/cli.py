"""The `rigsync` command line: one subcommand per module in rigsync.commands (each has add_parser(subparsers))."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from . import commands, outfiles


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The parser of every subcommand, or of `only` when it names one (its module alone is imported: `rigsync web`
    on the box then loads neither numpy nor what the other commands need)."""
    parser = argparse.ArgumentParser(
        prog="rigsync",
        description="rigsync tools: simulate the rig, export, inspect, plot and calibrate rigsync LCM logs.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    names = sorted(m.name for m in pkgutil.iter_modules(commands.__path__) if not m.name.startswith("_"))
    for name in ([only] if only in names else names):
        mod = importlib.import_module(f"{commands.__name__}.{name}")
        if hasattr(mod, "add_parser"):
            mod.add_parser(sub)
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
