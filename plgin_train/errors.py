"""How every entry point reports anticipated bad input: one line on stderr, a non-zero exit, no traceback.

Entry points (``python -m plgin_train``, ``scripts/*.py``, ``python -m plgin_train.data.*``) run their work
inside :func:`one_line_errors`. The errors it reports are the ones the code raises on purpose for inputs a
user can get wrong (a missing or corrupt file, a bad value, a run that diverged), each with a message that
names the file, line or key: ``ValueError`` (with its subclasses ``ConfigError``, ``CalibrationError``,
``CheckpointError``...), ``OSError`` (``FileNotFoundError``...) and :class:`ReportedError`. Anything else is a
bug and keeps its traceback. ``--debug`` (:func:`add_debug_flag`) shows the traceback of reported errors too.

This module imports nothing heavy, so a script can set up its error handling before importing torch.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Iterator
from contextlib import contextmanager


class ReportedError(Exception):
    """Base of the errors that are neither a bad value nor a file problem but still the user's to act on
    (e.g. training stopped after too many non-finite steps)."""


#: Exceptions an entry point reports as one line (module docstring).
USER_ERRORS: tuple[type[BaseException], ...] = (ValueError, OSError, ReportedError)

#: Exit status after an interrupt (Ctrl-C), the shell's convention 128 + SIGINT.
INTERRUPTED_STATUS = 130


def one_line(error: BaseException) -> str:
    """The message of ``error`` on one line.

    A message that carries a traceback as text (what ``DataLoader`` re-raises from a worker process: a
    "Caught X in DataLoader worker process N" headline, the worker's traceback, then the original
    ``X: message``) is reduced to its last line, the original error; any other message to its first line,
    except a report the project wrote (an error whose class sets ``is_report = True``, e.g. the data check's,
    bounded by its writer), which is returned whole: its lines name what is wrong.
    """
    if getattr(error, "is_report", False):
        return str(error).strip() or type(error).__name__
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    if not lines:
        return type(error).__name__
    if len(lines) > 1 and any(line.startswith("Traceback") or "Original Traceback" in line for line in lines):
        return lines[-1]
    return lines[0]


def add_debug_flag(parser: argparse.ArgumentParser) -> None:
    """Add ``--debug`` (show the full traceback of reported errors) to an entry point's parser."""
    parser.add_argument("--debug", action="store_true", help="show full tracebacks instead of one-line errors")


@contextmanager
def one_line_errors(debug: bool = False) -> Iterator[None]:
    """Turn :data:`USER_ERRORS` raised inside the block into ``SystemExit("error: <message>")`` (Python prints
    the message on stderr and exits with status 1), an interrupt into ``interrupted`` and status 130.
    ``debug`` re-raises instead."""
    try:
        yield
    except USER_ERRORS as error:
        if debug:
            raise
        raise SystemExit(f"error: {one_line(error)}") from None
    except KeyboardInterrupt:
        if debug:
            raise
        print("interrupted", file=sys.stderr, flush=True)
        raise SystemExit(INTERRUPTED_STATUS) from None
