"""`ndob reproduce table2|table4`: the paper's simulation study and experiment twin.

Each study lives in ``ndob.studies.<name>``; its command-line side (``add_arguments(parser)``
and ``run_cli(args) -> int``: arguments, progress and the printed report) in
``ndob.commands.<name>``. Missing studies are simply not offered.
"""

from __future__ import annotations

import argparse

from . import optional_module

STUDIES = {
    "table2": "the simulation study of Sec. 4 (3-DOF arm, inclined plane): Table 2, Figs. 3-10",
    "table4": "the SCARA experiment of Sec. 5 emulated at 2 ms with encoders only: Table 4, Figs. 13-16",
}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("reproduce", help="reproduce the paper's tables and figures")
    studies = p.add_subparsers(dest="study", metavar="STUDY", required=True)
    for name, help_text in STUDIES.items():
        module = optional_module(f"ndob.commands.{name}")
        if module is None:
            continue
        sp = studies.add_parser(name, help=help_text, description=help_text)
        module.add_arguments(sp)
        sp.set_defaults(handler=module.run_cli)
