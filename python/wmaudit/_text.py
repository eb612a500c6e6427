"""Text from files someone else wrote, made safe to print on a terminal.

A release's names and strings reach the human output of ``verify`` and the one-line errors.
Printed raw, a terminal control sequence in a study name could move the cursor, redraw a line as
PASS or hide the real summary. :func:`printable` shows every character that is not printable —
C0/C1 controls (ESC, carriage return, backspace, ...), DEL, line and paragraph separators,
format characters such as bidirectional overrides and zero-width joiners, unpaired surrogates —
as its Python escape (``\\x1b``, ``\\u202e``), and leaves everything else as it is. Machine
output (``--json``) is unchanged: JSON escapes control characters itself.
"""

from __future__ import annotations

import re
import unicodedata

_UNPRINTABLE = {"Cc", "Cf", "Cs", "Co", "Cn", "Zl", "Zp"}


_SHORT = {"\n": "\\n", "\r": "\\r", "\t": "\\t"}


def _escape(char: str) -> str:
    if char in _SHORT:
        return _SHORT[char]
    code = ord(char)
    if code < 0x100:
        return f"\\x{code:02x}"
    if code < 0x10000:
        return f"\\u{code:04x}"
    return f"\\U{code:08x}"


def printable(text: str) -> str:
    """``text`` with every unprintable character (see the module docstring) escaped."""
    if text.isprintable():
        return text
    return "".join(_escape(c) if unicodedata.category(c) in _UNPRINTABLE else c for c in text)


#: The repr of a NumPy scalar (NumPy 2 writes ``np.float64(0.5)``, ``np.int64(3)``, ``np.True_``).
_NUMPY_SCALAR = re.compile(r"\bnp\.(?:float|int|uint|bool|str|bytes|longdouble|half|single|double|longlong|ulonglong"
                           r"|intc|uintc|intp|uintp|short|ushort|byte|ubyte)\d*_?\(([^()]*)\)")
_NUMPY_BOOL = re.compile(r"\bnp\.(True|False)_")


def plain_numbers(text: str) -> str:
    """``text`` with every NumPy scalar repr as the plain value it holds: ``np.float64(0.5)`` as
    ``0.5``, ``np.int64(3)`` as ``3``, ``np.True_`` as ``True`` (what an error message that
    formats a user's value with ``!r`` would otherwise show)."""
    if "np." not in text:
        return text
    return _NUMPY_BOOL.sub(r"\1", _NUMPY_SCALAR.sub(r"\1", text))


__all__ = ["plain_numbers", "printable"]
