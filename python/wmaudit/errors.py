"""The one base of every error wmaudit raises on purpose.

``except wmaudit.WmauditError`` catches them all; each also keeps the built-in base callers
caught before it existed (``ProtocolError`` is still a ``ValueError``, ``SealError`` a
``RuntimeError``), so existing handlers go on working.
"""


class WmauditError(Exception):
    """An input, artifact or run that wmaudit refuses; the message names the file and field."""
