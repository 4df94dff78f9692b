"""Start a node's ``main(argv)`` in a forked child of the TESTER: a process of its own, with
the node's imports already done.

Under the VM's TCG a node process spends 30-50 s importing (numpy, scipy through filterpy,
cantools, python-can) before its loop starts, and the tier starts a node 16 times: about
ten minutes of CI spent on imports alone. Forking a process that has imported the node's
module already starts the same code at once. What runs is what the console script runs
(``afc-controller`` is ``afc_embedded.cli.controller:main``) with the same argv; the child
has its own pid, sockets, scheduling policy and signals, exits with main's return value, and
dies with the TESTER (PR_SET_PDEATHSIG), so kill -9, SIGINT and exit codes mean what they
mean for a node started by its console script. What the child does not inherit from the
TESTER: its standard streams (the node's log file instead), its interval timer (pytest-
timeout's alarm), its signal handlers and its logging handlers.

The console scripts themselves (``--help``, argument errors, exit statuses) are tested as
real executables by the default suite (``tests/unit/test_cli.py``).
"""

from __future__ import annotations

import importlib
import logging
import os
import signal
import subprocess
import sys
import time
import traceback
from pathlib import Path
from typing import IO

from tests.cli_helpers import MODULES
from tests.integration.two_process_runner import _die_with_parent


class ForkedNode:
    """The part of ``subprocess.Popen``'s interface the rig uses, for a forked child."""

    def __init__(self, pid: int, args: list[str]) -> None:
        self.pid = pid
        self.args = args
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid == self.pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        deadline = None if timeout is None else time.monotonic() + timeout
        while self.poll() is None:
            if deadline is not None and time.monotonic() >= deadline:
                raise subprocess.TimeoutExpired(self.args, timeout or 0.0)
            time.sleep(0.05)
        assert self.returncode is not None
        return self.returncode

    def kill(self) -> None:
        if self.poll() is None:
            os.kill(self.pid, signal.SIGKILL)  # our own child, by pid


def fork_node(
    name: str, argv: list[str], log: IO[bytes], cwd: Path, env: dict[str, str]
) -> ForkedNode:
    """``name``'s ``main(argv)`` in a forked child (in ``cwd``, with ``env``) writing to
    ``log``; returns at once."""
    module = importlib.import_module(MODULES[name])
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid != 0:
        return ForkedNode(pid, [name, *argv])
    code = 1
    try:  # the child: never returns into the TESTER's code
        _die_with_parent()
        os.chdir(cwd)
        os.environ.clear()
        os.environ.update(env)
        signal.setitimer(signal.ITIMER_REAL, 0.0)
        for sig in (signal.SIGTERM, signal.SIGALRM, signal.SIGUSR1, signal.SIGUSR2):
            signal.signal(sig, signal.SIG_DFL)
        signal.signal(signal.SIGINT, signal.default_int_handler)
        devnull = os.open(os.devnull, os.O_RDONLY)
        os.dup2(devnull, 0)
        os.dup2(log.fileno(), 1)
        os.dup2(log.fileno(), 2)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        root = logging.getLogger()
        for h in list(root.handlers):
            root.removeHandler(h)
        root.setLevel(logging.WARNING)
        sys.argv = [name, *argv]
        rc = module.main(argv)
        code = int(rc or 0)
    except SystemExit as e:
        code = e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    except BaseException:
        traceback.print_exc()
        code = 1
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)
