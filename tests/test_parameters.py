"""Parameters: the paper's defaults, TOML loading and validation."""

import numpy as np
import pytest

from rrc_rrs_pin.errors import ParameterError
from rrc_rrs_pin.rrc_rrs.parameters import Parameters


def test_defaults_are_the_papers_example():
    """The defaults are the section-4 values of the paper (SPEC.md)."""
    p = Parameters()
    assert (p.b1, p.b2, p.b3, p.b4) == (0.22, 0.12, 0.15, 0.12)
    assert all(p.link_length(i, j) == 0.20 for i in (1, 2, 3) for j in (1, 2))
    assert (p.m0, p.Jx, p.Jy, p.Jz) == (8.5, 4.5e-2, 1.2e-1, 1.7e-1)
    assert (p.m11, p.m21, p.m31, p.m12, p.m22, p.m32) == (0.35, 0.35, 0.35, 0.34, 0.38, 0.38)
    assert (p.J11, p.J21, p.J31, p.J12, p.J22, p.J32) == (1.3e-3, 1.3e-3, 1.3e-3, 1.2e-3, 1.6e-3, 1.6e-3)
    assert p.g == 9.8


def test_papers_platform_inertia_is_flagged_unphysical():
    """Jx + Jy = 0.165 < Jz = 0.17 breaks the triangle inequality; a realisable one passes."""
    assert not Parameters().platform_inertia_is_physical
    assert Parameters(Jz=0.16).platform_inertia_is_physical


def test_toml_round_trip(tmp_path):
    """A TOML file keyed by the symbols loads, at top level or under [parameters]."""
    (tmp_path / "a.toml").write_text("b1 = 0.25\nm0 = 9\n")
    (tmp_path / "b.toml").write_text("[parameters]\nb1 = 0.25\nm0 = 9\n")
    for name in ("a.toml", "b.toml"):
        p = Parameters.from_toml(tmp_path / name)
        assert p.b1 == 0.25 and p.m0 == 9.0 and p.b2 == 0.12


@pytest.mark.parametrize(
    "text, words",
    [
        ("l11 = -0.2", ["'l11'", "> 0", "-0.2"]),
        ("m0 = 0", ["'m0'", "> 0"]),
        ("b5 = 0.1", ["unknown parameter 'b5'", "did you mean"]),
        ("m0 = 'heavy'", ["'m0'", "number", "heavy"]),
        ("m0 = true", ["'m0'", "number"]),
        ("b4 = 0.01\nl21 = 0.05\nl22 = 0.05", ["leg 2 cannot assemble", "0.1", "0.11"]),
        ("b1 = ", ["not valid TOML"]),
        (f"m0 = {10**400}", ["'m0'", "too large", "1.798e+308"]),
        ("m0 = inf", ["'m0'", "finite", "inf"]),
        ("Jx = nan", ["'Jx'", "finite", "nan"]),
        ("m0 = [1, 2]", ["'m0'", "number"]),
    ],
)
def test_bad_parameters_name_the_key_and_rule(tmp_path, text, words):
    """Each broken rule raises ParameterError naming the key, the value and the rule."""
    path = tmp_path / "bad.toml"
    path.write_text(text + "\n")
    with pytest.raises(ParameterError) as error:
        Parameters.from_toml(path)
    message = str(error.value)
    assert "\n" not in message
    for word in words:
        assert word in message


def test_missing_file_is_a_parameter_error(tmp_path):
    """A missing file is reported, not a traceback."""
    with pytest.raises(ParameterError, match="cannot read"):
        Parameters.from_toml(tmp_path / "none.toml")


def test_parameters_are_frozen():
    """The dataclass cannot be changed in place."""
    with pytest.raises(AttributeError):
        Parameters().b1 = 1.0


def test_numpy_scalars_are_accepted_and_stored_as_floats():
    """Parameters(m0=np.float32(8)) works, as the TOML reader's floats do."""
    p = Parameters(m0=np.float32(8), b1=np.float64(0.25))
    assert p.m0 == 8.0 and type(p.m0) is float and p.b1 == 0.25


def test_a_byte_order_mark_and_a_folder(tmp_path):
    """A UTF-8 BOM is accepted; a folder or /dev/zero in place of the file is a one-line error."""
    (tmp_path / "bom.toml").write_bytes(b"\xef\xbb\xbfm0 = 9\n")
    assert Parameters.from_toml(tmp_path / "bom.toml").m0 == 9.0
    with pytest.raises(ParameterError, match="Is a directory"):
        Parameters.from_toml(tmp_path)
    with pytest.raises(ParameterError, match="not a regular file"):
        Parameters.from_toml("/dev/zero")
