"""Command line of the design studies: one sub-command ("verb") per study, from a registry.

    python -m rrc_rrs_pin.study workspace|sweep|optimize --config STUDY.toml --out DIR [--scheduler ADDR] [--workers N]

A verb is a :class:`Verb`: its name, a one-line help, an optional hook that
adds its own options, and ``run(args) -> list of paths written``. Every verb
gets the common options (--config, --out, --scheduler, --workers, --quiet).
Another study joins the command with one call, e.g.::

    register(Verb("gains", "tune the PD gains of the tracking controller", gains.run_cli))

Errors (ClosedLoopError) become one line on stderr and exit code 2; a verb
computes and renders everything before it writes a file, so a failure leaves
no partial outputs (a sweep's results files, appended as designs finish, are
the one exception, by design: they are what a re-run resumes from).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from collections.abc import Callable
from pathlib import Path

from ..errors import ClosedLoopError

PROG = "python -m rrc_rrs_pin.study"

log = logging.getLogger("rrc_rrs_pin")


@dataclasses.dataclass(frozen=True)
class Verb:
    """One sub-command.

    Attributes:
        name: the word on the command line.
        help: one line for --help.
        run: does the work from the parsed arguments; returns the files written.
        add_arguments: adds the verb's own options to its sub-parser, or None.
        description: a paragraph for the verb's own --help.
    """

    name: str
    help: str
    run: Callable[[argparse.Namespace], list[Path]]
    add_arguments: Callable[[argparse.ArgumentParser], None] | None = None
    description: str = ""


STUDY_EXTRA_MODULES = ("dask", "distributed", "scipy")
"""What the study extra installs (pip install 'rrc_rrs_pin[study]')."""

missing_extra: str | None = None
"""The first module of the study extra found missing at import, if any (set by the package)."""

VERBS: dict[str, Verb] = {}
"""The registered verbs, in the order --help lists them."""


def register(verb: Verb) -> Verb:
    """Add (or replace) a verb of the command."""
    VERBS[verb.name] = verb
    return verb


def _common_arguments(parser: argparse.ArgumentParser, verb: str) -> None:
    parser.add_argument("--config", type=Path, required=True, metavar="STUDY.toml",
                        help=f"the study file (example: rrc_rrs_pin/configs/studies/{verb}.toml)")  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path("out") / verb, metavar="DIR", help=f"output folder (default: out/{verb})")
    parser.add_argument("--scheduler", metavar="ADDR", help="address of a running dask scheduler, e.g. tcp://10.0.0.5:8786 "
                        "(default: start a LocalCluster on this machine)")  # fmt: skip
    parser.add_argument("--workers", type=int, metavar="N", help="worker processes of the LocalCluster (default: one per core; "
                        "0 runs every evaluation in this process)")  # fmt: skip
    parser.add_argument("--quiet", action="store_true", help="no progress bar; print only the paths written")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Design studies of the 2-RRC/1-RRS parallel manipulator: workspace and singularity maps, "
        "design sweeps and dimension optimisation, with every evaluation a task on dask.distributed.",
        epilog="A study file is a run config ([parameters], [trajectory], [run]: the base design) plus "
        "[workspace], [study] and [optimize] tables; see rrc_rrs_pin/configs/studies/ and "
        "rrc_rrs_pin/study/_spec.py for every key.",
    )
    verbs = parser.add_subparsers(dest="verb", required=True, metavar="|".join(VERBS))
    for verb in VERBS.values():
        sub = verbs.add_parser(verb.name, help=verb.help, description=verb.description or verb.help)
        _common_arguments(sub, verb.name)
        if verb.add_arguments is not None:
            verb.add_arguments(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    if missing_extra is not None:
        print(f"{PROG}: error: the design studies need the study extra, which is not installed "
              f"(no module named {missing_extra!r}): pip install 'rrc_rrs_pin[study]'", file=sys.stderr)  # fmt: skip
        return 2
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="rrc_rrs_pin: %(levelname)s: %(message)s")
    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the paper's known inertia note
    if args.workers != 0 or args.scheduler:
        import distributed  # noqa: F401  its import sets its loggers' levels, so quieten them after it

        # The cluster's own chatter (and the tracebacks of connections closed at shutdown) is not the
        # user's business: a worker that dies is handled by the scheduler's retries.
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
    try:
        for path in VERBS[args.verb].run(args):
            print(f"wrote {path}")
        return 0
    except ClosedLoopError as error:
        print(f"{PROG} {args.verb}: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG} {args.verb}: interrupted; a sweep keeps its finished designs in {args.out}: run it again to resume",
              file=sys.stderr)  # fmt: skip
        return 130
