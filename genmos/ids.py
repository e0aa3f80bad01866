"""The one id rule (robot, object, action and request ids) and how user text is shown.

Every id that crosses the wire or names an object in a config obeys
:data:`ID_RULE`: 1..128 characters of ``[A-Za-z0-9_.-]``. :func:`shown` is the
only form in which user-supplied text appears in an error message or a log
line: escaped (no newline or control character survives) and truncated.
"""

from __future__ import annotations

import re

from genmos.errors import InvalidInputError

ID_MAX_LEN = 128
ID_RULE = f"1..{ID_MAX_LEN} chars of [A-Za-z0-9_.-]"
_ID = re.compile(r"[A-Za-z0-9_.\-]{1," + str(ID_MAX_LEN) + "}")
SHOWN_MAX = 100  # characters of user text kept in messages and logs


def shown(value, limit: int = SHOWN_MAX) -> str:
    """``repr``-escaped ``value`` (a str or anything with a str form), cut to ``limit`` characters.

    The result is one printable line: newlines, control and non-ASCII characters
    are escaped; a cut text ends with ``...(N chars)`` giving the original length.
    """
    text = value if isinstance(value, str) else str(value)
    cut = text[:limit]
    out = ascii(cut)
    if len(text) > limit:
        out += f"...({len(text)} chars)"
    return out


_CONTROL = re.compile(r"[\x00-\x1f\x7f-\x9f\u2028\u2029]")


def one_line(text: str, limit: int = 1000) -> str:
    """``text`` as one line: control characters escaped (``\\n``, ``\\x1b`` ...), cut to ``limit``.

    For messages that are ours but may quote user input (a YAML parser error, say).
    """
    out = _CONTROL.sub(lambda m: ascii(m.group())[1:-1], text)
    if len(out) > limit:
        out = out[:limit] + f"...({len(out)} chars)"
    return out


def is_valid_id(value) -> bool:
    return isinstance(value, str) and _ID.fullmatch(value) is not None


def check_id(value, name: str) -> str:
    """``value`` if it obeys :data:`ID_RULE`, else InvalidInputError naming ``name``."""
    if not is_valid_id(value):
        raise InvalidInputError(f"{name} must be {ID_RULE}, got {shown(value)}")
    return value
