"""The rigsync command line: --version, and every argument of every subcommand with help text and its default."""
import argparse
import subprocess
import sys

from rigsync import cli


def test_rigsync_version_names_the_package_version():
    from importlib import metadata
    r = subprocess.run([sys.executable, "-m", "rigsync.cli", "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith(f"rigsync {metadata.version('rigsync')}"), r.stdout + r.stderr


def test_every_argument_has_help_and_every_option_its_default():
    missing = []

    def walk(parser, name):
        fmt = parser._get_formatter()
        for a in parser._actions:
            if isinstance(a, argparse._SubParsersAction):
                for n, sp in a.choices.items():
                    walk(sp, f"{name} {n}")
                continue
            if isinstance(a, (argparse._HelpAction, argparse._VersionAction)):
                continue
            h = fmt._expand_help(a) if a.help else ""
            if not h:
                missing.append(f"{name} {a.dest}: no help")
            elif a.option_strings and a.nargs != 0 and not a.required and "default" not in h.lower():
                missing.append(f"{name} {a.option_strings[-1]}: no default in its help")
    walk(cli.build_parser(), "rigsync")
    assert not missing, "\n".join(missing)
    # the defaults shown are the parser's own (the formatter adds them): `rigsync sim --seed` defaults to 0
    sub = [a for a in cli.build_parser("sim")._actions if isinstance(a, argparse._SubParsersAction)][0]
    assert "random seed of every simulator (default: 0)" in " ".join(sub.choices["sim"].format_help().split())
