"""The protocol layer's exceptions: one module, one base class."""

from __future__ import annotations

from afc_embedded.errors import AfcError

__all__ = ["DbcError", "EncodeError", "ProtocolError", "UnknownMessageError"]


class ProtocolError(AfcError):
    """Base class of every error raised by ``afc_embedded.protocol``."""


class DbcError(ProtocolError):
    """The DBC file is missing, unreadable, malformed or breaks the contract.

    The message always names the file and what is wrong with it, so a command line can print
    it as its one error line.
    """

    def __init__(self, path: str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = path
        self.problem = problem


class EncodeError(ProtocolError, ValueError):
    """A frame cannot be encoded: unknown message or signal, missing signal, NaN/Inf, out of
    range, unknown enum label. A ``ValueError`` so callers that validate inputs catch it."""


class UnknownMessageError(ProtocolError, KeyError):
    """A message name that the DBC does not define (lookups other than ``encode``)."""

    def __str__(self) -> str:
        # KeyError's str() quotes its argument; keep the plain message.
        return str(self.args[0]) if self.args else ""
