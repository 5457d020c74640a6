"""Generate docs/cli.md, the CLI reference, from the argparse parsers (``python -m strokelab.cli_reference``).

A test checks that the committed docs/cli.md and the README's command table match the parsers.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from .cli import build_parser

DOC = Path(__file__).resolve().parent.parent / "docs" / "cli.md"


def subcommands(parser: argparse.ArgumentParser | None = None) -> dict:
    """``{name: subparser}`` in display order."""
    parser = parser or build_parser()
    for action in parser._actions:  # argparse offers no public accessor for subparsers
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def render() -> str:
    """The Markdown text of docs/cli.md."""
    os.environ["COLUMNS"] = "100"
    parser = build_parser()
    help_of = {a.dest: a.help for a in parser._subparsers._group_actions[0]._choices_actions}
    lines = ["# strokelab command-line reference", "",
             "Generated from the parsers by `python -m strokelab.cli_reference`; do not edit by hand.", "",
             "Every command that reads input exits with code 2 and one line naming the file, row or field on",
             "bad input, and 1 on an internal error; outputs are written atomically.", "",
             "```", parser.format_help().rstrip(), "```", ""]
    for name, sub in subcommands(parser).items():
        lines += [f"## strokelab {name}", "", help_of.get(name, ""), "", "```", sub.format_help().rstrip(), "```", ""]
    return "\n".join(lines)


def main() -> int:
    from mocap.base import write_text
    write_text(DOC, render())
    print(f"wrote {DOC}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
