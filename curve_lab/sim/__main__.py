"""``python -m curve_lab.sim``: the same as ``curve sim``."""

import argparse
import logging

from curve_core.cli.command import CommandError
from curve_lab.sim.cli import add_arguments, run

if __name__ == "__main__":
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    cli = argparse.ArgumentParser(
        prog="python -m curve_lab.sim",
        description="Generate a benchmark domain's sequences (JSON lines).",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    add_arguments(cli)
    try:
        raise SystemExit(run(cli.parse_args()))
    except CommandError as exc:  # one line naming the fix, status 2, as `curve sim` does
        cli.error(str(exc))
