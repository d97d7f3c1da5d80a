"""The one command line of rrc_rrs_pin, with a subcommand per front-end.

    rrc-rrs-pin run|study|gains|show [ARGS...]      (or: python -m rrc_rrs_pin ...)

``python -m rrc_rrs_pin.run`` and ``python -m rrc_rrs_pin.study`` keep
working. Each subcommand's module is imported only when it is chosen, so
that ``--help`` answers at once.
"""

from __future__ import annotations

import importlib
import sys

PROG = "rrc-rrs-pin"

SUBCOMMANDS = {
    "run": ("rrc_rrs_pin.cli.run", "the paper's example end to end: tables, figures, outputs and the meshcat animation"),
    "study": ("rrc_rrs_pin.study._cli", "design studies: workspace and singularity maps, sweeps, dimensional synthesis"),
    "gains": ("rrc_rrs_pin.cli.gains", "a PD-gain study of computed torque in one batched rollout"),
    "show": ("rrc_rrs_pin.cli.show", "any mechanism (URDF + closures, robot.yaml, MJCF): assemble, simulate or follow, animate"),
}
"""Each subcommand: the module whose ``main(argv)`` runs it, and its one-line help."""


def usage() -> str:
    width = max(map(len, SUBCOMMANDS))
    lines = [f"usage: {PROG} {{{','.join(SUBCOMMANDS)}}} [ARGS...]", "", "subcommands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in SUBCOMMANDS.items()]
    lines += ["", f"'{PROG} <subcommand> --help' describes each one."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage(), file=sys.stdout if argv else sys.stderr)
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in SUBCOMMANDS:
        print(f"{PROG}: error: unknown subcommand {name!r} (valid: {', '.join(SUBCOMMANDS)})", file=sys.stderr)
        return 2
    # The subcommand's imports (numpy, Pinocchio, matplotlib) take a second or more: a SIGTERM or Ctrl-C that
    # arrives meanwhile gets the same one line and exit code as one that arrives while it computes.
    from ._lifecycle import EXIT_INTERRUPTED, Terminated, install_signal_handlers, terminated_exit

    install_signal_handlers()
    try:
        module = importlib.import_module(SUBCOMMANDS[name][0])
    except Terminated as terminated:  # named as the subcommand names itself (e.g. "rrc-rrs-pin show: ...")
        return terminated_exit(f"{PROG} {name}", terminated)
    except KeyboardInterrupt:
        print(f"{PROG} {name}: interrupted while starting; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    return module.main(rest)
