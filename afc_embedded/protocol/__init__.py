"""afc_embedded.protocol: the CAN contract (DBC), the codec and AUTOSAR E2E Profile 2."""

from afc_embedded.protocol.codec import (
    ACCEPTED_CLASSES,
    EXPECTED_MESSAGES,
    PROTECTED_MESSAGES,
    UNKNOWN_NAME,
    Decoded,
    FrameClass,
    SignalValue,
    WheelchairCodec,
    default_dbc_location,
)
from afc_embedded.protocol.e2e import E2EReceiver, E2ESender, E2EStatus
from afc_embedded.protocol.errors import (
    DbcError,
    EncodeError,
    ProtocolError,
    UnknownMessageError,
)

__all__ = [
    "ACCEPTED_CLASSES",
    "EXPECTED_MESSAGES",
    "PROTECTED_MESSAGES",
    "UNKNOWN_NAME",
    "DbcError",
    "Decoded",
    "E2EReceiver",
    "E2ESender",
    "E2EStatus",
    "EncodeError",
    "FrameClass",
    "ProtocolError",
    "SignalValue",
    "UnknownMessageError",
    "WheelchairCodec",
    "default_dbc_location",
]
