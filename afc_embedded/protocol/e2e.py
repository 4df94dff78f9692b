"""AUTOSAR E2E Profile 2 for classic CAN frames: protect, check, and the receiver state.

Layout (``docs/protocol.md``): byte 0 is the CRC8H2F (polynomial 0x2F, init 0xFF, xor-out 0xFF)
over bytes 1..n-1 and then ``DataIDList[counter]``; the low nibble of byte 1 is a 4-bit alive
counter. The CRC itself comes from the ``autosar-e2e`` package (a C implementation), this
module only keeps the counter bookkeeping. Pure: no I/O, no clock.

Receiver classification (one :class:`E2EReceiver` per message, ``MaxDeltaCounter`` default 2),
with ``delta = (received - last_valid) mod 16``:

* CRC wrong -> ``WRONG_CRC``; the state does not change (the counter of a bad frame is noise).
* first frame after construction or :meth:`E2EReceiver.reset` -> ``OK``, adopted as reference.
* ``delta == 0`` -> ``REPEATED`` (state unchanged).
* ``delta == 1`` -> ``OK``; ``2 <= delta <= window`` -> ``OK_SOME_LOST``.
* ``delta > window`` -> ``WRONG_SEQUENCE``; its counter becomes the new reference (re-sync).
* :meth:`E2EReceiver.check_no_data` (a cycle without a frame) -> ``NO_NEW_DATA``.

``window`` is ``MaxDeltaCounter``; like AUTOSAR Profile 2 it grows by one on every
``check_no_data`` (capped at 14) and returns to ``MaxDeltaCounter`` on the next accepted
frame, so frames lost while the watchdog was already counting silent cycles are reported as
``OK_SOME_LOST`` instead of ``WRONG_SEQUENCE``: staleness is the watchdog's job, the counter's is
order and repetition. ``widen_on_no_data=False`` turns the growth off.

Resync rule: after a ``WRONG_SEQUENCE`` frame, ``sync_frames`` further in-window frames must
follow before frames are accepted again; those frames are also reported ``WRONG_SEQUENCE``
(not trusted yet). The default ``sync_frames=0`` re-syncs on the next frame: the frame that
follows the wrong-sequence one in order is ``OK``.
"""

from __future__ import annotations

import enum

from e2e.crc import calculate_crc8_h2f
from e2e.p02 import e2e_p02_check, e2e_p02_protect

__all__ = [
    "ACCEPTED",
    "COUNTER_MODULO",
    "DATA_ID_LIST_LENGTH",
    "MAX_DELTA_LIMIT",
    "E2EReceiver",
    "E2ESender",
    "E2EStatus",
    "compute_crc",
    "counter_of",
    "crc_ok",
    "parse_data_id_list",
    "protect",
]

COUNTER_MODULO = 16
DATA_ID_LIST_LENGTH = 16
# AUTOSAR caps MaxDeltaCounter at 14: a delta of 15 is one step *back*, never "some lost".
MAX_DELTA_LIMIT = 14
_COUNTER_MASK = 0x0F
_MIN_LENGTH = 2  # CRC byte + counter byte


class E2EStatus(enum.Enum):
    """Result of one receiver check."""

    __hash__ = object.__hash__  # singletons: identity hashing, no Python-level call

    OK = "OK"
    OK_SOME_LOST = "OK_SOME_LOST"
    REPEATED = "REPEATED"
    WRONG_SEQUENCE = "WRONG_SEQUENCE"
    WRONG_CRC = "WRONG_CRC"
    NO_NEW_DATA = "NO_NEW_DATA"


#: The statuses whose data may be used.
ACCEPTED: frozenset[E2EStatus] = frozenset({E2EStatus.OK, E2EStatus.OK_SOME_LOST})
# As module names for the good-frame path: on Python 3.11 ``E2EStatus.OK`` goes through
# EnumType.__getattr__ on every read.
_OK, _OK_SOME_LOST = E2EStatus.OK, E2EStatus.OK_SOME_LOST


def parse_data_id_list(text: str) -> bytes:
    """Parse the DBC attribute ``E2EDataIDList``: exactly 32 hex digits -> 16 bytes."""
    cleaned = text.strip()
    if len(cleaned) != 2 * DATA_ID_LIST_LENGTH:
        raise ValueError(
            f"E2EDataIDList must be {2 * DATA_ID_LIST_LENGTH} hex digits, got {len(cleaned)}"
        )
    try:
        return bytes.fromhex(cleaned)
    except ValueError:
        raise ValueError(f"E2EDataIDList is not hexadecimal: {cleaned!r}") from None


def _check_data_id_list(data_id_list: bytes) -> bytes:
    if len(data_id_list) != DATA_ID_LIST_LENGTH:
        raise ValueError(f"a DataIDList has {DATA_ID_LIST_LENGTH} bytes, got {len(data_id_list)}")
    return bytes(data_id_list)


def counter_of(payload: bytes | bytearray) -> int:
    """The alive counter of a protected payload (low nibble of byte 1)."""
    return payload[1] & _COUNTER_MASK


def compute_crc(payload: bytes | bytearray, data_id_list: bytes) -> int:
    """CRC8H2F over ``payload[1:]`` and then ``DataIDList[counter]`` (the value of byte 0)."""
    crc = calculate_crc8_h2f(bytes(payload[1:]))
    return calculate_crc8_h2f(bytes((data_id_list[counter_of(payload)],)), crc, False)


def protect(payload: bytearray, data_id_list: bytes, counter: int) -> None:
    """Write ``counter`` into the low nibble of byte 1 and the CRC into byte 0, in place.

    The high nibble of byte 1 is data and is kept.
    """
    if not 0 <= counter < COUNTER_MODULO:
        raise ValueError(f"E2E counter must be 0..15, got {counter}")
    if len(payload) < _MIN_LENGTH:
        raise ValueError(f"a protected payload has at least {_MIN_LENGTH} bytes")
    payload[1] = (payload[1] & 0xF0) | counter
    e2e_p02_protect(payload, data_id_list, length=len(payload), increment_counter=False)


def crc_ok(payload: bytes | bytearray, data_id_list: bytes) -> bool:
    """True if byte 0 is the correct Profile 2 CRC of the payload."""
    if len(payload) < _MIN_LENGTH:
        return False
    return bool(e2e_p02_check(payload, data_id_list, length=len(payload)))


class E2ESender:
    """Sender side: one alive counter per message, +1 per frame, wrapping at 16."""

    __slots__ = ("_counter", "_data_id_list")

    def __init__(self, data_id_list: bytes, first_counter: int = 0) -> None:
        self._data_id_list = _check_data_id_list(data_id_list)
        if not 0 <= first_counter < COUNTER_MODULO:
            raise ValueError(f"E2E counter must be 0..15, got {first_counter}")
        self._counter = first_counter

    @property
    def next_counter(self) -> int:
        """The counter the next :meth:`protect` without ``counter`` will use."""
        return self._counter

    def protect(self, payload: bytearray, counter: int | None = None) -> int:
        """Protect ``payload`` in place and return the counter used.

        ``counter`` forces a value (replay and skip tests) and leaves the sender's own sequence
        untouched.
        """
        if counter is None:
            counter = self._counter
            self._counter = (counter + 1) % COUNTER_MODULO
        protect(payload, self._data_id_list, counter)
        return counter


class E2EReceiver:
    """Receiver side of one protected message: CRC and counter check, classification.

    See the module docstring for the classes, the window growth and the resync rule.
    """

    __slots__ = (
        "_data_id_list",
        "_last",
        "_max_delta",
        "_sync_frames",
        "_sync_left",
        "_widen",
        "_window",
    )

    def __init__(
        self,
        data_id_list: bytes,
        max_delta_counter: int = 2,
        *,
        sync_frames: int = 0,
        widen_on_no_data: bool = True,
    ) -> None:
        self._data_id_list = _check_data_id_list(data_id_list)
        if not 1 <= max_delta_counter <= MAX_DELTA_LIMIT:
            raise ValueError(
                f"MaxDeltaCounter must be 1..{MAX_DELTA_LIMIT}, got {max_delta_counter}"
            )
        if sync_frames < 0:
            raise ValueError(f"sync_frames must be >= 0, got {sync_frames}")
        self._max_delta = max_delta_counter
        self._sync_frames = sync_frames
        self._widen = widen_on_no_data
        self._last: int | None = None
        self._window = max_delta_counter
        self._sync_left = 0

    @property
    def max_delta_counter(self) -> int:
        return self._max_delta

    @property
    def window(self) -> int:
        """The largest counter delta accepted by the next check."""
        return self._window

    @property
    def last_counter(self) -> int | None:
        """The reference counter, or None while waiting for the first frame."""
        return self._last

    @property
    def synchronised(self) -> bool:
        """True when the next in-window frame would be accepted."""
        return self._last is not None and self._sync_left == 0

    def reset(self) -> None:
        """Forget the sequence: the next frame with a good CRC is accepted as the first one."""
        self._last = None
        self._window = self._max_delta
        self._sync_left = 0

    def check_no_data(self) -> E2EStatus:
        """A cycle passed without a frame of this message."""
        if self._widen and self._last is not None:
            self._window = min(self._window + 1, MAX_DELTA_LIMIT)
        return E2EStatus.NO_NEW_DATA

    def check(self, payload: bytes | bytearray) -> E2EStatus:
        """Classify one received payload and update the state."""
        if len(payload) < _MIN_LENGTH or not e2e_p02_check(
            payload, self._data_id_list, length=len(payload)
        ):
            return E2EStatus.WRONG_CRC
        counter = payload[1] & _COUNTER_MASK
        last = self._last
        if last is None:
            self._adopt(counter)
            return E2EStatus.OK
        delta = (counter - last) % COUNTER_MODULO
        if delta == 0:
            return E2EStatus.REPEATED
        if delta <= self._window:
            self._last = counter  # _adopt, inline: the path of every good frame
            self._window = self._max_delta
            if self._sync_left:
                self._sync_left -= 1
                return E2EStatus.WRONG_SEQUENCE
            return _OK if delta == 1 else _OK_SOME_LOST
        self._adopt(counter)
        self._sync_left = self._sync_frames
        return E2EStatus.WRONG_SEQUENCE

    def _adopt(self, counter: int) -> None:
        self._last = counter
        self._window = self._max_delta
