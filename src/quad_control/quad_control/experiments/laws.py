"""``python -m quad_control.experiments.laws list [--paper | --extra]``: law names, one a line.

``--paper``: only the paper's laws (Tables 3-4), ``--extra``: only the others; both in report
order. Scripts read the list from here instead of writing it.
"""

from __future__ import annotations

import argparse

from quad_control.core.controllers import law_names


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; see the module docstring."""
    ap = argparse.ArgumentParser(
        prog="python -m quad_control.experiments.laws", description=__doc__.splitlines()[0]
    )
    ap.add_argument("command", choices=("list",))
    which = ap.add_mutually_exclusive_group()
    which.add_argument("--paper", action="store_const", const=True, dest="paper")
    which.add_argument("--extra", action="store_const", const=False, dest="paper")
    args = ap.parse_args(argv)
    for name in law_names(args.paper):
        print(name)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
