"""Write urdf/rrc_rrs.urdf from the paper's parameters (or a TOML file given as argument)."""

import argparse
from pathlib import Path

from rrc_rrs_pin.rrc_rrs.parameters import Parameters
from rrc_rrs_pin.resources import URDF_PATH
from rrc_rrs_pin.rrc_rrs.urdf import generate_urdf
from rrc_rrs_pin.outputs import atomic_write


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("parameters", nargs="?", type=Path, help="TOML file of parameters (default: the paper's)")
    parser.add_argument("--out", type=Path, default=URDF_PATH, help=f"URDF to write (default: {URDF_PATH})")
    args = parser.parse_args()
    params = Parameters.from_toml(args.parameters) if args.parameters else Parameters()
    text = generate_urdf(params)
    atomic_write(args.out, lambda handle: handle.write(text))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
