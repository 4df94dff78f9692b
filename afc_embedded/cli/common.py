"""What every command line shares: one-line errors, logging, signals, the frame log."""

from __future__ import annotations

import argparse
import logging
import math
import signal
import sys
from collections.abc import Callable
from pathlib import Path
from types import FrameType
from typing import NoReturn

import can

EXIT_USAGE = 2
EXIT_RUNTIME = 1


class OneLineParser(argparse.ArgumentParser):
    """argparse that reports bad input as one line (plus the usage hint) and exits 2."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def fail(prog: str, message: str, code: int = EXIT_USAGE) -> NoReturn:
    print(f"{prog}: error: {message}", file=sys.stderr)
    raise SystemExit(code)


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v <= 0:
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return v


def nonneg_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(v) or v < 0:
        raise argparse.ArgumentTypeError(f"expected a finite number >= 0, got {text!r}")
    return v


def setup_logging(verbosity: int, quiet: bool = False) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbosity > 1 else logging.INFO)
    logging.basicConfig(
        level=level, format="%(asctime)s %(name)s %(levelname)s: %(message)s", stream=sys.stderr
    )
    # python-can is chatty at INFO about config discovery; keep the node's own log readable.
    logging.getLogger("can").setLevel(max(level, logging.WARNING))


class StopFlag:
    """Set by SIGINT/SIGTERM; the run loop polls it so the node can brake before exiting."""

    def __init__(self) -> None:
        self.set = False
        self.signal_name = ""

    def install(self) -> None:
        def handler(signum: int, _frame: FrameType | None) -> None:
            self.set = True
            self.signal_name = signal.Signals(signum).name

        signal.signal(signal.SIGINT, handler)
        signal.signal(signal.SIGTERM, handler)

    def __call__(self) -> bool:
        return self.set


class FrameLog:
    """Every frame a node sends or accepts, written by ``can.Logger`` (.asc, .blf, .log, ...)."""

    def __init__(self, path: str) -> None:
        suffixes = {".asc", ".blf", ".csv", ".db", ".log", ".mf4", ".trc", ".txt"}
        if Path(path).suffix.lower() not in suffixes:
            raise ValueError(f"--log {path}: unknown log format; use one of {sorted(suffixes)}")
        self._logger = can.Logger(path)

    def tap(self) -> Callable[[can.Message], None]:
        return self._logger.on_message_received

    def close(self) -> None:
        self._logger.stop()
