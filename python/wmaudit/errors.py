"""The one base of every error wmaudit raises on purpose.

``except wmaudit.WmauditError`` catches them all, and the command line turns each into one line
and exit status 2 (``wmaudit.cli.main``). Each also keeps the built-in base callers would catch
for it (``ArgumentError`` and ``ProtocolError`` are ``ValueError``s, ``ArgumentTypeError`` a
``TypeError``, ``SealError`` a ``RuntimeError``), so ``except ValueError`` goes on working.
Errors of their own kind live beside what raises them (``ProtocolError`` in ``protocol``,
``ManifestError`` in ``release``, ...); these are the general ones.
"""

from wmaudit._text import plain_numbers


class WmauditError(Exception):
    """An input, artifact or run that wmaudit refuses; the message names the file and field.
    Its text shows NumPy scalars as plain numbers (``0.5``, never ``np.float64(0.5)``)."""

    def __str__(self) -> str:
        return plain_numbers(super().__str__())


class ArgumentError(WmauditError, ValueError):
    """A value passed to a wmaudit function that it refuses; the message starts with the argument's name."""


class ArgumentTypeError(WmauditError, TypeError):
    """An argument of the wrong type; the message starts with the argument's name."""


class NotReady(WmauditError, RuntimeError):
    """An object used before it can be: a model applied before it is fitted or loaded, an
    environment stepped before it is reset."""


class MissingExtra(WmauditError, ImportError):
    """A feature whose optional dependencies are not installed; the message names the pip extra."""


class AlreadyWritten(WmauditError, FileExistsError):
    """An artifact that is written once (a seal, a release) exists already."""


__all__ = ["AlreadyWritten", "ArgumentError", "ArgumentTypeError", "MissingExtra", "NotReady", "WmauditError"]
