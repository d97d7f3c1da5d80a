"""Command line of the design studies: one sub-command ("verb") per study, from a registry.

    python -m rrc_rrs_pin.study workspace|sweep|optimize --config STUDY.toml --out DIR [--scheduler ADDR] [--workers N]

A verb is a :class:`Verb`: its name, a one-line help, an optional hook that
adds its own options, and ``run(args) -> list of paths written``. Every verb
gets the common options (--config, --out, --scheduler, --workers, --quiet).
Another study joins the command with one call, e.g.::

    register(Verb("gains", "tune the PD gains of the tracking controller", gains.run_cli))

Every verb keeps the promises of ``run`` (see rrc_rrs_pin.cli._lifecycle and
rrc_rrs_pin.outputs.OutputSet): errors (ClosedLoopError) are one line on
stderr with exit code 2, Ctrl-C exits 130 and SIGTERM 143 with the workers
quiet; the outputs are one set owned by "study <verb>", staged and committed
at once (a folder holding another command's set is refused), except a
sweep's results files, appended in its own folder as designs finish, by
design: they are what a re-run resumes from.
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
        description="Design studies of the 2-RRC/1-RRS or of any mechanism given as a URDF template: workspace and "
        "singularity maps, design sweeps, dimensional synthesis (one objective or a Pareto set) and tolerance studies, "
        "with every evaluation a task on dask.distributed.",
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


def _missing_extra_exit(name: str) -> int:
    print(f"{PROG}: error: the design studies need the study extra, which is not installed "
          f"(no module named {name!r}): pip install 'rrc_rrs_pin[study]'", file=sys.stderr)  # fmt: skip
    return 2


RESUMABLE_VERBS = ("sweep", "optimize")
"""Verbs that write into their folder as they go (each design as it finishes), so that a re-run resumes (see OutputSet's ``resume``)."""


def _run_verb(args: argparse.Namespace) -> int:
    from ..outputs import OutputSet

    verb = VERBS[args.verb]
    resume = verb.name in RESUMABLE_VERBS
    out = Path(args.out)
    with OutputSet(out, None, command=f"study {verb.name}", resume=resume) as staged:
        if not resume:
            args.out = staged.staging  # the verb writes its files there; the set's commit moves them
        written = verb.run(args)
    args.out = out
    for path in written:
        # A staged verb named its files in the staging folder; the commit moved them into ``out``.
        print(f"wrote {path if resume else out / Path(path).name}")
    return 0


def main(argv: list[str] | None = None) -> int:
    from ..cli._lifecycle import run_command

    if missing_extra is not None:
        return _missing_extra_exit(missing_extra)
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.WARNING, format="rrc_rrs_pin: %(levelname)s: %(message)s")
    logging.getLogger("rrc_rrs_pin.rrc_rrs.model").setLevel(logging.ERROR)  # the paper's known inertia note

    def body() -> int:
        if args.workers != 0 or args.scheduler:
            try:
                import distributed  # noqa: F401  its import sets its loggers' levels, so quieten them after it
            except ModuleNotFoundError as error:
                if (error.name or "").split(".")[0] in STUDY_EXTRA_MODULES:
                    return _missing_extra_exit(error.name)
                raise
            # The cluster's own chatter (and the tracebacks of connections closed at shutdown) is not the
            # user's business: a worker that dies is handled by the scheduler's retries.
            logging.getLogger("distributed").setLevel(logging.CRITICAL)
        return _run_verb(args)

    return run_command(
        f"{PROG} {args.verb}", body,
        interrupted=f"the previous outputs in {args.out} are unchanged (a sweep keeps its finished designs: run it again to resume)",
    )  # fmt: skip
