"""``python -m rrc_rrs_pin.run``: the paper's example, as ``rrc-rrs-pin run`` (see rrc_rrs_pin/cli/run.py)."""

import sys

from .cli.run import main

if __name__ == "__main__":
    sys.exit(main())
