"""Command lines refuse an option given twice: argparse keeps the last silently, so
`--noise-pos 1e-5 ... --noise-pos 1e-3` would run with a value the user may not have meant.

UniqueOptionsParser is the base of every project parser (calib.cli.StreamParser, and
mjcf's); each parser, subcommands included, checks the options it owns.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from typing import Any, NoReturn


def repeated_option(parser: argparse.ArgumentParser, args: Sequence[str]) -> str | None:
    """The message for the first option of `parser` given twice in `args`, else None.

    Long options only (the project has no short ones but -h), abbreviations and the
    `--name=value` form resolved as argparse does; the help option and everything after
    a bare `--` are left alone. A flag and its negation (--gravity, --no-gravity) are one
    option.
    """
    owned = parser._option_string_actions  # argparse's own table: option string -> action
    seen: dict[int, str] = {}
    for token in args:
        if token == "--":
            break
        if not token.startswith("--"):
            continue
        name = token.split("=", 1)[0]
        action = owned.get(name)
        if action is None and parser.allow_abbrev:
            matches = {id(a): a for o, a in owned.items() if o.startswith(name)}
            action = next(iter(matches.values())) if len(matches) == 1 else None
        if action is None or isinstance(action, argparse._HelpAction):
            continue
        if id(action) in seen:
            first = seen[id(action)]
            both = "" if first == name else f" (as {first} and {name})"
            return (
                f"option {action.option_strings[0]} given twice{both}: give it once (the "
                "last would win silently)"
            )
        seen[id(action)] = name
    return None


class UniqueOptionsParser(argparse.ArgumentParser):
    """argparse.ArgumentParser refusing a repeated option (repeated_option); a usage error
    is one `error:` line and exit code 2, as every user error of the project."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"error: {self.prog}: {message} (see --help)\n")

    def parse_known_args(  # type: ignore[override]
        self, args: Sequence[str] | None = None, namespace: Any = None
    ) -> tuple[argparse.Namespace, list[str]]:
        message = repeated_option(self, sys.argv[1:] if args is None else list(args))
        if message is not None:
            self.error(message)
        return super().parse_known_args(args, namespace)
