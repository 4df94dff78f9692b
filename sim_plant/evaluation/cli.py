"""``afc-eval``: regenerate and extend the paper's results through the real node code.

Each subcommand is its own module; run ``afc-eval SUBCOMMAND --help`` for its options.
"""

from __future__ import annotations

import argparse
import sys
from importlib import import_module

from afc_embedded import __version__
from afc_embedded.cli.common import OneLineParser, fail
from afc_embedded.errors import AfcError

PROG = "afc-eval"
SUBCOMMANDS = ("table1", "cascade", "plot", "sweep", "ablation", "report")

EPILOG = """\
subcommands, in the order a reproduction needs them:
  table1    the paper's Table 1 (controllers x 5 scenarios), seeds and 95 % intervals
  cascade   the paper's Fig. 10: position error under slip, flat, bump, fault-free phases
  plot      re-plot a recorded run from its CAN log and the DBC alone
  sweep     a fault's amplitude x onset x duration; curvature verdict; local pool or Dask
  ablation  ANTIFRAGILE with each of its three parts switched off, on the 5 scenarios
  report    all of the above into docs/results.md (one command regenerates the page)

examples:
  afc-eval table1 --out results/
  afc-eval plot results/runs/antifragile-bump-left-s0.blf
  afc-eval sweep --out sweep/ --fault flat --amplitudes 0.01:0.05:5 --onsets 10,20,30
  afc-eval report --out docs/

Every run is the whole node code (codec, E2E, scheduler, controller, plant) on python-can's
virtual bus in lock-step, scored against the plant's ground truth (SimTruth).
"""


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog=PROG,
        description=__doc__.splitlines()[0] if __doc__ else None,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = p.add_subparsers(dest="command", metavar="SUBCOMMAND", parser_class=OneLineParser)
    sub.required = True
    for name in SUBCOMMANDS:
        import_module(f"sim_plant.evaluation.{name}").add_parser(sub)
    return p


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv
    from sim_plant.scenario import ScenarioError

    try:
        code: int = args.func(args)
    except (AfcError, ValueError, OSError, ScenarioError) as e:
        fail(PROG, str(e))
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return code


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
