"""``python -m rrc_rrs_pin run|study|gains``: see rrc_rrs_pin/cli/__init__.py."""

import sys

from .cli import main

if __name__ == "__main__":
    sys.exit(main())
