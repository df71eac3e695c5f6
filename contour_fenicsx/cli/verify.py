"""``contour-fenicsx verify CASE [options]``: run a verification case."""

from __future__ import annotations

import argparse
from typing import Any

from contour_fenicsx.cli import add_out_option, common_options
from contour_fenicsx.verify import load_cases


def add_parser(subparsers: Any) -> argparse.ArgumentParser:
    """Register ``verify`` and one sub-parser per registered case."""
    cases = load_cases()
    p = subparsers.add_parser(
        "verify",
        help="run a verification case against an analytic or literature reference",
        description="Run a verification case; prints {case, parameters, computed, reference, rel_error, passed}. "
        "Exit status 1 when the case does not pass.",
    )
    sub = p.add_subparsers(dest="case", metavar="CASE", parser_class=type(p))
    sub.required = True
    for name in sorted(cases):
        case = cases[name]
        cp = sub.add_parser(name, help=case.summary, description=case.summary, parents=[common_options()])
        add_out_option(cp, required=False)
        for opt in case.options:
            flag = "--" + opt.name.replace("_", "-")
            if opt.flag:
                cp.add_argument(flag, dest=opt.name, action="store_true", help=opt.help)
            else:
                cp.add_argument(
                    flag, dest=opt.name, type=opt.type, default=opt.default, nargs=opt.nargs,
                    choices=opt.choices, help=f"{opt.help} (default: {opt.default})",
                )
        cp.set_defaults(handler=run, case_obj=case)
    return p


def run(args: argparse.Namespace, *, out: Any, comm: Any) -> dict:
    """Run the chosen case with the parsed options."""
    case = args.case_obj
    kwargs = {opt.name: getattr(args, opt.name) for opt in case.options}
    result = case.run(comm=comm, **kwargs)
    if out is not None:
        out.write_json(f"verify-{case.name}.json", result)
    return result
