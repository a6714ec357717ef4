"""How every robodesc command ends on bad input: one line naming the input, exit 2, no traceback.

    @cli_main(RecordError, PushError)
    def main(argv: list[str] | None = None) -> int: ...

A `main` wrapped by `cli_main` that raises one of the listed errors, a draccus parsing error (whose
innermost cause is the config's own message) or an argparse usage error (unknown flag, missing value)
prints `error: <message>` on one line to stderr and returns the error's `exit_code` attribute, else 2.
`--debug` anywhere in the arguments is taken out of them and lets the error through with its traceback.
Errors that are not listed are bugs: they keep their traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import sys
from collections.abc import Callable, Iterator

BAD_INPUT = 2
DEBUG_FLAG = "--debug"


class UsageError(ValueError):
    """A command line argparse (or draccus' argparse) cannot parse: unknown flag, missing value."""


@contextlib.contextmanager
def _usage_errors_raise() -> Iterator[None]:
    """Makes argparse's `error()` raise `UsageError` in the block instead of printing usage and exiting.

    draccus builds its parser on argparse, so this covers both kinds of command line.
    """

    def error(self, message: str):
        raise UsageError(f"{self.prog}: {message} (see --help)")

    original = argparse.ArgumentParser.error
    argparse.ArgumentParser.error = error
    try:
        yield
    finally:
        argparse.ArgumentParser.error = original


def error_line(e: BaseException) -> str:
    """The one-line message of a bad-input error.

    draccus wraps a config's own error (which names the input) in a `ParsingError`, and a value it cannot
    convert in a `DecodingError` that names the flag, caused by Python's bare conversion error.
    """
    import draccus

    while isinstance(e, draccus.utils.ParsingError) and e.__cause__ is not None:
        if isinstance(e, draccus.utils.DecodingError) and not isinstance(
            e.__cause__, draccus.utils.ParsingError
        ):
            break
        e = e.__cause__
    text = " ".join(line.strip() for line in str(e).splitlines() if line.strip())
    return text or type(e).__name__


def cli_main(*errors: type[BaseException]) -> Callable:
    """Decorates a CLI `main(argv=None) -> int` so that bad input ends in one line and exit 2.

    Args:
        *errors: The error classes that mean bad input for this command (their subclasses too).
    """
    import draccus

    known = (UsageError, draccus.utils.ParsingError, *errors)

    def wrap(main: Callable[..., int]) -> Callable[..., int]:
        @functools.wraps(main)
        def run(argv: list[str] | None = None) -> int:
            argv = list(sys.argv[1:] if argv is None else argv)
            debug = DEBUG_FLAG in argv
            argv = [a for a in argv if a != DEBUG_FLAG]
            try:
                with _usage_errors_raise():
                    return main(argv)
            except known as e:
                if debug:
                    raise
                sys.stderr.write(f"error: {error_line(e)}\n")
                return getattr(e, "exit_code", BAD_INPUT)

        return run

    return wrap
