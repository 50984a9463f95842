"""Subcommands of the rigsync CLI: each module defines add_parser(subparsers) and sets func."""
