"""``afc-eval ablation``: ANTIFRAGILE with each of its three parts switched off, on the five
Table 1 scenarios, as a table of RMSE of x_e, y_e and phi_e.

The parts are switched off by configuration overrides (:data:`ABLATIONS`), validated by the
configuration's own checks. A build whose controller package lacks a switch says so, names
it, and runs nothing.
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from afc_embedded.errors import ConfigError
from sim_plant.evaluation import paper
from sim_plant.evaluation.common import add_pool_options, fmt, out_dir, write_json
from sim_plant.evaluation.controllers import UnavailableError, build_config
from sim_plant.evaluation.docblock import replace_block
from sim_plant.evaluation.runs import ERRORS, RunSpec, run_specs, versions
from sim_plant.evaluation.stats import rank

HELP = "ANTIFRAGILE with each of its three parts switched off, on the 5 Table 1 scenarios"
EPILOG = """\
examples:
  afc-eval ablation --out results/

The variants and the configuration overrides that make them (TOML-style, applied to the
default configuration of the antifragile controller):
  full                       (none)
  no-variable-structure      [antifragile] variable_structure = false
                             (a plain kinematic tracking law instead of the sliding surfaces)
  no-singular-perturbation   [antifragile] singular_perturbation_pid = false
                             (the conventional PID inner loop instead)
  no-curvature-regime        [antifragile] curvature_regime = false
                             (no curvature-aware gain scheduling)
Writes ablation.md and ablation.json. With --doc PAGE it also writes the table into the
page's generated block "ablation" (docs/controllers/antifragile.md has one; afc-eval
report fills it), with this command named above it:
  afc-eval ablation --out results/ --doc docs/controllers/antifragile.md
"""

#: The generated block of a Markdown page that --doc (and afc-eval report) fills.
DOC_BLOCK = "ablation"
COMMAND = "afc-eval ablation --out DIR"

#: Variant name -> configuration overrides. The one place that names the switches.
ABLATIONS: dict[str, Mapping[str, Any]] = {
    "full": {},
    "no-variable-structure": {"antifragile": {"variable_structure": False}},
    "no-singular-perturbation": {"antifragile": {"singular_perturbation_pid": False}},
    "no-curvature-regime": {"antifragile": {"curvature_regime": False}},
}


def switch_names(overrides: Mapping[str, Any]) -> list[str]:
    out: list[str] = []
    for k, v in overrides.items():
        if isinstance(v, Mapping):
            out.extend(f"{k}.{sk}" for sk in v)
        else:
            out.append(k)
    return out


def check_switches(ablations: Mapping[str, Mapping[str, Any]] = ABLATIONS) -> None:
    """Raise :class:`UnavailableError` naming every switch this build lacks."""
    missing: list[str] = []
    first = ""
    for name, ov in ablations.items():
        try:
            build_config("antifragile", ov, where=f"ablation {name}")
        except (UnavailableError, ConfigError) as e:
            missing.extend(switch_names(ov))
            first = first or str(e)
    if missing:
        raise UnavailableError(
            f"the ANTIFRAGILE ablation switches are not in this build: {', '.join(missing)} "
            f"(the configuration says: {first.split('; expected')[0]})"
        )


def run_ablation(
    out: Path,
    duration_s: float | None = None,
    jobs: int | None = None,
    progress: bool = True,
    ablations: Mapping[str, Mapping[str, Any]] = ABLATIONS,
) -> dict[str, Any]:
    check_switches(ablations)
    out.mkdir(parents=True, exist_ok=True)
    specs = [
        RunSpec("antifragile", sc, 0, ov, duration_s, tag=name)
        for name, ov in ablations.items()
        for sc in paper.SCENARIOS
    ]
    run = run_specs(specs, jobs=jobs, desc="ablation", progress=progress)
    rows = [
        {
            "variant": r["tag"],
            "scenario": r["scenario"],
            "overrides": r["overrides"],
            **{e: r["rmse"][e] for e in ERRORS},
        }
        for r in run.results
    ]
    data = {
        "variants": {k: dict(v) for k, v in ablations.items()},
        "rows": rows,
        "timing": run.timing(),
        "versions": versions(),
    }
    text = format_ablation(rows, list(ablations))
    write_json(out / "ablation.json", data)
    (out / "ablation.md").write_text(text + "\n")
    data["text"] = text
    return data


def format_ablation(rows: Sequence[dict[str, Any]], variants: Sequence[str]) -> str:
    lines: list[str] = []
    for err in ERRORS:
        means = {
            v: sum(r[err] for r in rows if r["variant"] == v) / len(paper.SCENARIOS)
            for v in variants
        }
        ranks = rank(means)
        lines += [
            f"RMSE of {err}:",
            "",
            "| variant | " + " | ".join(paper.SCENARIOS) + " | mean | rank |",
            "|---|" + "---|" * (len(paper.SCENARIOS) + 2),
        ]
        for v in variants:
            vals = [
                fmt(next(r[err] for r in rows if r["variant"] == v and r["scenario"] == s))
                for s in paper.SCENARIOS
            ]
            lines.append(f"| {v} | " + " | ".join(vals) + f" | {fmt(means[v])} | {ranks[v]} |")
        lines.append("")
    return "\n".join(lines)


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "ablation",
        help=HELP,
        description=__doc__,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory")
    p.add_argument(
        "--doc",
        metavar="PAGE",
        help=f"also write the table into PAGE's generated block {DOC_BLOCK!r} "
        "(e.g. docs/controllers/antifragile.md)",
    )
    add_pool_options(p)
    p.set_defaults(func=main)


def write_doc(page: str | Path, data: dict[str, Any], command: str = COMMAND) -> None:
    """The ablation table, with its conditions, into ``page``'s generated block."""
    body = (
        "ANTIFRAGILE on the whole node code in lock-step, the paper's conditions (no fault "
        f"compensation), seed 0, {data['timing']['runs']} runs; RMSE against the plant's "
        "ground truth (m, m, rad); rank: the order of the mean over the five scenarios, "
        "1 = best.\n\n" + data["text"]
    )
    replace_block(page, DOC_BLOCK, command, body)


def main(args: argparse.Namespace) -> int:
    check_switches()
    out = out_dir(args.out)
    data = run_ablation(out, args.duration, args.jobs, progress=not args.no_progress)
    print(data["text"])
    print(f"wrote {out / 'ablation.md'}, {out / 'ablation.json'}")
    if args.doc:
        write_doc(args.doc, data, "afc-eval " + " ".join(args.argv))
        print(f"wrote the {DOC_BLOCK!r} block of {args.doc}")
    return 0
