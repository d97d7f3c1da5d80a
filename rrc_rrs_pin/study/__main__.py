"""``python -m rrc_rrs_pin.study``: see rrc_rrs_pin/study/_cli.py."""

import sys

from ._cli import main

if __name__ == "__main__":
    sys.exit(main())
