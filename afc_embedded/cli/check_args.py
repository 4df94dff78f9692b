"""``--check [S] [--jog [--yes]]``: what the bring-up check is asked to do, validated."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass

from afc_embedded.errors import AfcError

JOG_HELP = (
    "with --check: after the listen-only report, jog each wheel in turn (WHEELS LIFTED, an "
    "emergency stop in reach): forward at 1.0 rad/s for 1.5 s, then the controlled stop; "
    "reports per wheel the direction the encoder saw and the counts per revolution measured "
    "against the configured ones. Asks for confirmation on the terminal (docs/hil.md)"
)
YES_HELP = "with --jog: do not ask for confirmation (scripted use; the wheels must be lifted)"


@dataclass(frozen=True)
class CheckRequest:
    seconds: float
    jog: bool = False
    confirmed: bool = False  # --yes: no question on the terminal


def add_check_arguments(g: argparse._ArgumentGroup) -> None:
    g.add_argument("--jog", action="store_true", help=JOG_HELP)
    g.add_argument("--yes", action="store_true", help=YES_HELP)


def check_request(args: argparse.Namespace) -> CheckRequest | None:
    """``args.check`` as a CheckRequest (None without --check); bad combinations raise."""
    check, jog, yes = args.check, getattr(args, "jog", False), getattr(args, "yes", False)
    if isinstance(check, CheckRequest):
        return check
    if check is None:
        if jog or yes:
            raise AfcError(f"{'--jog' if jog else '--yes'}: only with --check")
        return None
    if yes and not jog:
        raise AfcError("--yes: only with --jog")
    if jog and getattr(args, "dry_run", False):
        raise AfcError("--jog drives the wheels: not with --dry-run")
    if jog and not yes and not sys.stdin.isatty():
        raise AfcError(
            "--jog: needs a confirmation typed on a terminal (the wheels must be lifted); "
            "for scripted use pass --yes"
        )
    return CheckRequest(float(check), jog, yes)


def confirm_jog(ask: Callable[[str], str] | None = None) -> bool:
    """Ask on the terminal (``input``); only the answer ``yes`` jogs."""
    print(
        "afc-controller --check --jog: each wheel in turn will be driven FORWARD at 1.0 rad/s "
        "for 1.5 s (about a quarter revolution), then stopped.\n"
        "The wheels must be OFF THE GROUND and an emergency stop in reach.",
        file=sys.stderr,
    )
    try:
        answer = (ask or input)("Type 'yes' to jog: ")
    except EOFError:
        return False
    return str(answer).strip().lower() == "yes"
