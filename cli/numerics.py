"""``lander numerics``: the arithmetic level in force here, or a command run at it.

``lander numerics`` prints the level (portable or native), the CPU as its arithmetic needs
it named, the kernels numpy, torch, MKL and OpenBLAS run, and the variables that hold
them. ``lander numerics -- CMD ...`` runs CMD with those variables set, so that a script
of one's own (or an old checkout's) computes at the same level as ``lander``.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from typing import Any

from lander import numerics


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "numerics",
        usage="lander numerics [-h] [-- CMD [ARG ...]]",
        help="show the arithmetic level in force, or run a command at it",
        description=(
            "Show the arithmetic level in force (LANDER_NUMERICS=portable, the default, or "
            "native), or run a command at it: lander numerics -- python my_script.py"
        ),
    )
    p.add_argument(
        "cmd",
        nargs=argparse.REMAINDER,
        metavar="-- CMD",
        help="a command to run with the level's variables set",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if cmd:
        found = shutil.which(cmd[0])
        if found is None:  # as a shell says it, and with its status
            print(f"lander numerics: {cmd[0]}: command not found", file=sys.stderr)
            return 127
        os.execv(found, cmd)
    level = numerics.in_force(load_torch=True)
    print(f"level:     {level.mode}{f' ({level.note})' if level.note else ''}")
    print(f"cpu:       {level.cpu}")
    print(f"kernels:   {level.simd()}")
    print(f"libraries: {level.libraries()}")
    variables = numerics.describe_environment()
    shown = " ".join(f"{k}={v}" for k, v in variables.items()) or "(none)"
    print(f"variables: {shown}")
    return 0
