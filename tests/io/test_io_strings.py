"""std_msgs/String (the URDF on /robot_description) decoded by hand agrees with rosbags, and
payloads it does not handle go to rosbags instead of being misread."""

from __future__ import annotations

import numpy as np
import pytest

from collision_sensing.io import rosmsg
from collision_sensing.io.decode import StringDecoder

TEXTS = ["", "a", "ab", "abc", "<robot name='r'/>", "ünïcode " * 50, "x" * 70_001]


@pytest.mark.parametrize("encoding", ["cdr", "ros1"])
def test_parse_string_matches_rosbags(encoding: str) -> None:
    store = rosmsg.typestore(encoding)
    cls = store.types[rosmsg.STRING]
    ser = store.serialize_cdr if encoding == "cdr" else store.serialize_ros1
    de = store.deserialize_cdr if encoding == "cdr" else store.deserialize_ros1
    for text in TEXTS:
        payload = bytes(ser(cls(data=text), rosmsg.STRING))
        assert rosmsg.parse_string(payload, encoding) == text == de(payload, rosmsg.STRING).data
        # Cut short or with a length past the end: not a String this parser vouches for.
        assert rosmsg.parse_string(payload[:-1], encoding) is None


def test_parse_string_leaves_big_endian_cdr_to_rosbags() -> None:
    text = "<robot name='be'/>"
    raw = text.encode() + b"\x00"
    payload = b"\x00\x00\x00\x00" + len(raw).to_bytes(4, "big") + raw  # CDR_BE header
    assert rosmsg.parse_string(payload, "cdr") is None
    dec = StringDecoder("/robot_description", "cdr")
    buf = np.frombuffer(payload, np.uint8)
    dec.add(buf, np.array([0]), np.array([len(payload)]))
    assert dec.text == text
    assert dec.bad == 0


def test_undecodable_description_counts_as_bad() -> None:
    dec = StringDecoder("/robot_description", "cdr")
    payload = b"\x00\x01\x00\x00" + (1000).to_bytes(4, "little") + b"short"
    dec.add(np.frombuffer(payload, np.uint8), np.array([0]), np.array([len(payload)]))
    assert dec.text is None
    assert dec.bad == 1
