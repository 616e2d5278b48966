"""What every command line of the project shares (calib, bench, mjcf): the parser, the
argparse types, and the rule that turns a user error into one line and exit code 2.

Command lines refuse an option given twice: argparse keeps the last silently, so
`--noise-pos 1e-5 ... --noise-pos 1e-3` would run with a value the user may not have meant.
UniqueOptionsParser is the base of every project parser (StreamParser, and mjcf's); each
parser, subcommands included, checks the options it owns.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from typing import Any, NoReturn, TextIO, TypeVar

from calib.errors import CalibError
from calib.planning.candidates import MAX_BOX_ROTATION

T = TypeVar("T")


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


class StreamParser(UniqueOptionsParser):
    """argparse that writes to injected streams; a usage error (a repeated option too) is
    one line and exit code 2."""

    def __init__(self, *args: object, out: TextIO, err: TextIO, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
        self._out, self._err = out, err

    def _print_message(self, message: str, file: object = None) -> None:
        if message:
            (self._err if file is sys.stderr else self._out).write(message)


def whole_number(text: str, minimum: int = 0) -> int:
    """argparse type: a whole number >= `minimum` (0: a seed)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < minimum:
        raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
    return value


def comma_items(text: str) -> list[str]:
    """The items of a comma-separated option value, stripped; an empty one (two commas in
    a row, or one at an end) is an argparse error: a typo, never "no value"."""
    items = [t.strip() for t in text.split(",")]
    if not all(items):
        raise argparse.ArgumentTypeError(
            f"empty item in {text!r} (two commas in a row, or one at an end)"
        )
    return items


def comma_list(kind: Callable[[str], T], what: str) -> Callable[[str], tuple[T, ...]]:
    """argparse type: comma-separated values of `kind` (comma_items' rules; `what` names
    them in the error)."""

    def parse(text: str) -> tuple[T, ...]:
        items = comma_items(text)
        try:
            return tuple(kind(v) for v in items)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what}, got {text!r}"
            ) from None

    return parse


def positive_int(text: str) -> int:
    """argparse type: a whole number >= 1 (a count)."""
    return whole_number(text, 1)


def sigma(text: str) -> float:
    """argparse type: a finite number >= 0 (a noise standard deviation)."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (value >= 0 and value != float("inf")):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text}")
    return value


Handler = Callable[[argparse.Namespace, TextIO, TextIO], int]


def run_cli(
    build_parser: Callable[[TextIO, TextIO], argparse.ArgumentParser],
    handle: Handler,
    argv: Sequence[str] | None,
    stdout: TextIO | None,
    stderr: TextIO | None,
) -> int:
    """Parse, handle, and turn a CalibError into one `error: ...` line and exit code 2,
    Ctrl-C into one `interrupted` line and 130 (outputs are atomic: none is half written).

    Shared by the project's command lines (calib, bench); streams default to sys's.
    """
    out = sys.stdout if stdout is None else stdout
    err = sys.stderr if stderr is None else stderr
    parser = build_parser(out, err)
    try:
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:
        return int(exc.code) if isinstance(exc.code, int) else 2
    try:
        return handle(args, out, err)
    except CalibError as exc:
        err.write(f"error: {' '.join(str(exc).split())}\n")
        return 2
    except KeyboardInterrupt:
        err.write("interrupted: no output of this command was written or left half-written\n")
        return 130


def below_box_rotation(value: float, text: str) -> float:
    """`value` [rad], or argparse's error unless it is below MAX_BOX_ROTATION (a box
    half-width of rotation-vector components: beyond, two poses share one rotation)."""
    if value >= MAX_BOX_ROTATION:
        raise argparse.ArgumentTypeError(
            f"must be below {MAX_BOX_ROTATION:.4f} rad (pi/sqrt(3)), got {text}"
        )
    return value
