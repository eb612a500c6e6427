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


__all__ = ["printable"]
