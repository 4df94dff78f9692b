"""The codec builds its frames without calling can.Message(...): the frame must be the one
python-can's own constructor would build, slot for slot."""

from __future__ import annotations

import can
import pytest

from afc_embedded.protocol import WheelchairCodec
from tests.unit.test_fast_virtual import SLOTS as RECEIVER_COPY_SLOTS

# can.Message's slots as of python-can 4.x, except __weakref__: the ones a receiver's copy
# carries over, and the timestamp.
SLOTS = ("timestamp", *RECEIVER_COPY_SLOTS)

VALUES: dict[str, dict[str, float | int]] = {
    # the fast path (every signal a number in range)
    "MotorCommand": {"Mode": 1, "LeftSetpoint": 3.5, "RightSetpoint": -2.25},
    "ReferenceState": {"RefTime": 12.5, "RefX": 1.0, "RefY": -2.0, "RefHeading": 0.5},
    # the checking path (a multiplexed message)
    "TrackingState": {"Page": 0, "PoseX": 1.0, "PoseY": 2.0, "Heading": -0.5},
}


def test_every_slot_of_can_message_is_listed() -> None:
    assert set(SLOTS) | {"__weakref__"} == set(can.Message.__slots__)


@pytest.mark.parametrize("name", sorted(VALUES))
def test_encoded_frame_equals_python_cans_own(name: str) -> None:
    codec = WheelchairCodec.from_dbc()
    ours = codec.encode(name, VALUES[name])
    theirs = can.Message(
        arbitration_id=codec.frame_id(name), is_extended_id=False, dlc=8, data=ours.data
    )
    for slot in SLOTS:
        assert getattr(ours, slot) == getattr(theirs, slot), slot
        assert type(getattr(ours, slot)) is type(getattr(theirs, slot)), slot
    assert ours.data is theirs.data  # the payload itself, not a copy (as __init__ keeps it)
    assert ours.equals(theirs)  # python-can's own comparison, timestamp included
