"""The plain-text stage-controller protocol: grammar, encoding and parsing, shared by the driver
(`serial_stage.SerialStage`) and the simulated controller (`stage_controller_sim`).

One request, one reply, each one line of ASCII ended by LF (a CR before the LF is tolerated), at most
`MAX_LINE` bytes. Values always carry their unit: `mm` for linear axes, `deg` for rotary ones.

    request                               reply
    ID?                                   <identity text>
    AXES?                                 <axis>:<unit> ...                 e.g. "x:mm y:mm z:mm"
    MOV <axis> <value> <unit> ...         OK                                (one or more axes, atomic)
    POS? [<axis> ...]                     <axis> <value> <unit> ...         (all axes when none named)
    TGT? [<axis> ...]                     <axis> <value> <unit> ...         (last commanded targets)
    MOVING?                               0 | 1
    STOP                                  OK

Any request may be answered `ERR <CODE> <text>`; `ERROR_CODES` says what each code means to the driver.
A value is a plain decimal (`-1.234500`: no exponent, no nan/inf), sent with 6 decimals (1 nm, 1 udeg).

A request may start with a tag, `#<1-6 digits>`, which the reply then starts with too (`#12 POS? x` ->
`#12 x 1.000000 mm`). The driver tags every request, so that a reply arriving after its request timed out
is recognised as stale and skipped instead of being taken for the answer to the next request; a person
typing at a terminal can leave tags out.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Mapping

MAX_LINE = 256
"""Longest line (bytes, LF included) either side sends; a longer one is a protocol error."""

UNITS = ("mm", "deg")
DECIMALS = 6

COMMANDS = ("ID?", "AXES?", "MOV", "POS?", "TGT?", "MOVING?", "STOP")

ERROR_CODES: dict[str, tuple[str, str]] = {
    # code on the wire: (exception the driver raises, DeviceError.code)
    "LIMIT": ("InterlockError", "soft_limit"),       # target outside the controller's soft limits
    "INTERLOCK": ("InterlockError", "<first word of the text>"),  # another interlock refused the move
    "STALL": ("DeviceError", "stage_stalled"),       # an axis is stalled or the drive is disabled
    "FAULT": ("DeviceError", "controller_fault"),    # the controller's own fault (amplifier, encoder)
    "BUSY": ("DeviceError", "busy"),                 # the controller cannot take the command now
    "SYNTAX": ("DeviceError", "protocol"),           # the controller did not understand the request
    "AXIS": ("DeviceError", "protocol"),             # unknown axis
    "UNIT": ("DeviceError", "protocol"),             # wrong unit for the axis
    "VALUE": ("DeviceError", "protocol"),            # a value that is not a finite decimal
}
"""What an `ERR <CODE>` reply means; an unknown code is DeviceError "controller_error"."""

_NUMBER = re.compile(r"^[+-]?(\d+(\.\d*)?|\.\d+)$")
_AXIS = re.compile(r"^[a-z][a-z0-9_]{0,31}$")
_CODE = re.compile(r"^[A-Z][A-Z0-9_]{0,31}$")
_TAG = re.compile(r"^#\d{1,6}$")
TAG_MODULUS = 1_000_000


class WireFormatError(ValueError):
    """A line that does not follow the grammar. `code` is the ERR code a controller answers it with."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


def split_tag(line: str) -> tuple[str | None, str]:
    """(tag, rest) of a line: `("#12", "POS? x")` for "#12 POS? x", `(None, line)` for an untagged one."""
    head, _, rest = line.partition(" ")
    if _TAG.match(head):
        return head, rest.strip()
    return None, line


def with_tag(tag: str | None, text: str) -> str:
    return text if tag is None else f"{tag} {text}"


def default_unit(axis: str) -> str:
    """The unit the Stage Protocol gives an axis name: deg for `theta_*`, mm for the rest."""
    return "deg" if axis.startswith("theta_") else "mm"


def format_value(value: float) -> str:
    """A finite float as the wire's plain decimal."""
    if not math.isfinite(value):
        raise ValueError(f"Expected a finite value, got {value!r}")
    text = f"{value:.{DECIMALS}f}"
    return "0.000000" if text == "-0.000000" else text


def parse_value(text: str) -> float:
    """The wire's plain decimal as a float (WireFormatError "VALUE" for anything else)."""
    if not _NUMBER.match(text):
        raise WireFormatError("VALUE", f"not a plain decimal: {text!r}")
    return float(text)


def sanitise(text: str) -> str:
    """`text` made safe for one line of the wire: printable ASCII, no LF/CR, clipped."""
    clean = "".join(ch if " " <= ch <= "~" else " " for ch in text)
    return " ".join(clean.split())[: MAX_LINE - 32]


def encode_triples(values: Mapping[str, float], units: Mapping[str, str]) -> str:
    """`x 1.000000 mm y -2.500000 mm` for {x: 1.0, y: -2.5}."""
    return " ".join(f"{axis} {format_value(float(v))} {units[axis]}" for axis, v in values.items())


def parse_triples(text: str, units: Mapping[str, str]) -> dict[str, float]:
    """The inverse of `encode_triples`, checking every axis is known, once, in its unit."""
    words = text.split()
    if not words or len(words) % 3:
        raise WireFormatError("SYNTAX", f"expected <axis> <value> <unit> triples, got {text!r}")
    out: dict[str, float] = {}
    for i in range(0, len(words), 3):
        axis, value, unit = words[i: i + 3]
        if axis not in units:
            raise WireFormatError("AXIS", f"unknown axis {axis!r}; axes are {list(units)}")
        if unit != units[axis]:
            raise WireFormatError("UNIT", f"{axis} is in {units[axis]}, got {unit!r}")
        if axis in out:
            raise WireFormatError("SYNTAX", f"axis {axis!r} given twice")
        out[axis] = parse_value(value)
    return out


def encode_axes(units: Mapping[str, str]) -> str:
    """The AXES? reply: `x:mm y:mm theta_z:deg`."""
    return " ".join(f"{axis}:{unit}" for axis, unit in units.items())


def parse_axes(text: str) -> dict[str, str]:
    """The inverse of `encode_axes`, in the controller's order."""
    out: dict[str, str] = {}
    for word in text.split():
        axis, sep, unit = word.partition(":")
        if not sep or not _AXIS.match(axis) or unit not in UNITS or axis in out:
            raise WireFormatError("SYNTAX", f"expected <axis>:<mm|deg> words, got {text!r}")
        out[axis] = unit
    if not out:
        raise WireFormatError("SYNTAX", "no axes")
    return out


def is_axis_name(text: str) -> bool:
    return bool(_AXIS.match(text))


def parse_error(line: str) -> tuple[str, str] | None:
    """(code, text) of an `ERR <CODE> <text>` line, None for any other line; WireFormatError for an ERR
    line without a valid code."""
    if line != "ERR" and not line.startswith("ERR "):
        return None
    _, _, rest = line.partition(" ")
    code, _, text = rest.strip().partition(" ")
    if not _CODE.match(code):
        raise WireFormatError("SYNTAX", f"malformed error reply {line!r}")
    return code, text.strip()


def encode_error(code: str, text: str) -> str:
    if not _CODE.match(code):
        raise ValueError(f"Expected an upper-case error code, got {code!r}")
    return f"ERR {code} {sanitise(text)}".rstrip()


def split_words(line: str) -> tuple[str, list[str]]:
    """(command, arguments) of a request line."""
    words = line.split()
    if not words:
        return "", []
    return words[0], words[1:]


def check_axes_named(axes: Iterable[str], units: Mapping[str, str]) -> list[str]:
    """The axes of a `POS?`/`TGT?` request, all of them when none are named."""
    named = list(axes)
    for axis in named:
        if axis not in units:
            raise WireFormatError("AXIS", f"unknown axis {axis!r}; axes are {list(units)}")
    return named or list(units)
