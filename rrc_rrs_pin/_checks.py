"""Checks of scalar inputs shared by the dataclasses and the TOML reader.

Each returns the value as a plain Python float or int, so numpy scalars
(``np.float32(8)``, ``np.int64(3)``) are accepted wherever a number is, and
each raises a one-line :class:`~rrc_rrs_pin.errors.ParameterError` naming the
value and the rule it breaks.
"""

from __future__ import annotations

import ipaddress
import math
import numbers
import sys

from .closedloop._guards import check_work
from .errors import ParameterError

__all__ = ["LARGEST_FLOAT", "MAX_INTEGER_DIGITS", "check_work", "listen_address", "positive_number", "real_number", "whole_number"]

MAX_INTEGER_DIGITS = 19
"""Most digits of an integer field (a count, a seed): the int64 range, past any real count; a
5,000-digit integer is refused here in one line instead of by Python's int-string limit."""

LARGEST_FLOAT = sys.float_info.max
"""The largest finite double, ~1.8e308: the limit an integer such as 10**400 breaks."""


def real_number(value, what: str) -> float:
    """Return ``value`` as a finite float.

    Args:
        value: a real number: int, float or numpy scalar; not a bool.
        what: how the message names it, e.g. "'T1'".

    Raises:
        ParameterError: a non-number, an integer beyond the float range, or NaN/inf.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"{what} must be a number, got {value!r} ({type(value).__name__})")
    try:
        number = float(value)
    except OverflowError:
        raise ParameterError(f"{what} = {_short(value)} is too large: the limit is {LARGEST_FLOAT:.4g}") from None
    if not math.isfinite(number):
        raise ParameterError(f"{what} must be finite, got {number!r}")
    return number


def positive_number(value, what: str) -> float:
    """Return ``value`` as a finite float > 0 (see :func:`real_number`)."""
    number = real_number(value, what)
    if not number > 0.0:
        raise ParameterError(f"{what} must be > 0, got {number!r}")
    return number


def whole_number(value, what: str) -> int:
    """Return ``value`` as an int: a Python or numpy integer, not a bool or a float."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise ParameterError(f"{what} must be an integer, got {_short(value)} ({type(value).__name__})")
    number = int(value)
    if abs(number) >= 10**MAX_INTEGER_DIGITS:
        raise ParameterError(f"{what} = {_short(number)} has more than the {MAX_INTEGER_DIGITS} digits an integer field may have")
    return number


def _short(value) -> str:
    """A value's text cut short, a huge integer's to its magnitude, so that a message stays one readable line."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**24:
        return f"an integer of about {int(abs(value).bit_length() * 0.30103) + 1} digits"  # str() itself fails past 4300 digits
    text = repr(value) if isinstance(value, str) else str(value)
    if len(text) > 60:
        return text[:24] + f"...({len(text)} characters)"
    return text if len(text) <= 24 else f"{text[:6]}...({len(text)} digits)"


def listen_address(host, what: str = "host") -> str:
    """Return ``host`` if it is a unicast IP address this machine can listen on, else raise a ParameterError.

    Loopback (127.0.0.1, ::1), a wildcard (0.0.0.0, ::: every interface) or
    one of this machine's own addresses. Multicast (224.0.0.0/4, ff00::/8),
    the reserved 240.0.0.0/4 with the broadcast address 255.255.255.255, and
    IPv6 link-local addresses (which need a zone) are refused: a page cannot
    be served on them.
    """
    try:
        address = ipaddress.ip_address(str(host))
    except ValueError:
        raise ParameterError(f"{what} must be an IP address such as 127.0.0.1 or 0.0.0.0, got {host!r}") from None
    kind = (
        "a multicast address" if address.is_multicast
        else "a reserved or broadcast address" if address.version == 4 and address.is_reserved
        else "an IPv6 link-local address (it needs a zone)" if address.version == 6 and address.is_link_local
        else None
    )  # fmt: skip
    if kind is not None:
        raise ParameterError(
            f"{what} {host!r} is {kind}, not one a page can listen on; use 127.0.0.1 (this machine), "
            "0.0.0.0 (every interface) or one of this machine's unicast addresses"
        )
    return str(address)
