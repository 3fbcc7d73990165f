"""ID checks, the decision of a read, de-duplication and line framing."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.errors import BadTagIdError, MultipleTagsError, NoTagError
from edge.rfid.line import LineDecoder, LineFormat, LineKind, unescape
from edge.rfid.tags import Deduplicator, IdPolicy, TagRead

TAG = "E2801170000002000000C0DE"


def test_resolve_one_none_repeat() -> None:
    policy = IdPolicy()
    assert policy.resolve([TAG], "x") == TagRead(TAG, "x")
    assert policy.resolve([TAG, TAG, TAG], "x").tag_id == TAG
    assert policy.resolve([], "x") == TagRead(None, "x")


def test_two_tags_are_a_fault_even_if_one_is_foreign() -> None:
    with pytest.raises(MultipleTagsError, match="2 tags"):
        IdPolicy().resolve([TAG, "E2801170000002000000BEEF"], "x")
    with pytest.raises(MultipleTagsError):
        IdPolicy().resolve([TAG, "nonsense"], "x")


def test_pattern_rejects_foreign_ids() -> None:
    policy = IdPolicy("EPAL-[0-9]{6}", "ascii")
    assert policy.resolve(["EPAL-000123"], "x").tag_id == "EPAL-000123"
    with pytest.raises(BadTagIdError, match="EPAL"):
        policy.resolve(["EPAL-12"], "x")


def test_id_encodings() -> None:
    assert IdPolicy().from_bytes(bytes.fromhex("e200aa")) == "E200AA"
    ascii_policy = IdPolicy(encoding="ascii")
    assert ascii_policy.from_bytes(b"EPAL-000123\x00\x00") == "EPAL-000123"
    with pytest.raises(BadTagIdError, match="not printable ASCII"):
        ascii_policy.from_bytes(b"\x01\x02")
    assert IdPolicy.from_text("  e004010054 \r") == "E004010054"
    assert IdPolicy.from_text("EPal-1") == "EPal-1"


def test_bad_pattern_is_refused() -> None:
    with pytest.raises(ValueError, match="not a regular expression"):
        IdPolicy("[")


def test_require() -> None:
    assert TagRead(TAG).require() == TAG
    with pytest.raises(NoTagError):
        TagRead(None, "chafon").require()


def test_deduplicator_window() -> None:
    now = [0.0]
    dedup = Deduplicator(2.0, clock=lambda: now[0])
    assert dedup.is_new("A")
    now[0] = 1.5
    assert not dedup.is_new("A")  # a repeat within the window
    assert dedup.is_new("B")
    now[0] = 3.0
    assert not dedup.is_new("A")  # every sighting restarts the window
    now[0] = 5.1
    assert dedup.is_new("A")


# ---------------------------------------------------------------- line framing


def test_unescape() -> None:
    assert unescape(r"\r\n") == b"\r\n"
    assert unescape(r"\x02") == b"\x02"
    assert unescape("#\\r") == b"#\r"


def test_unsynced_decoder_drops_the_partial_first_line() -> None:
    decoder = LineDecoder(b"\r\n", synced=False)
    assert decoder.feed(b"75C74F\r\nE00401005475C74F\r\n") == [b"E00401005475C74F"]


def test_overlong_line_is_dropped_and_resynced() -> None:
    decoder = LineDecoder(b"\r\n", max_line=16)
    assert decoder.feed(b"A" * 40) == []
    assert decoder.feed(b"BBBB\r\nE004\r\n") == [b"E004"]


@given(
    st.lists(st.text("0123456789ABCDEF", min_size=1, max_size=24), max_size=5),
    st.lists(st.integers(0, 200), max_size=6),
)
@settings(max_examples=100, deadline=None)
def test_line_round_trip_in_pieces(ids: list[str], cuts: list[int]) -> None:
    fmt = LineFormat(prefix=b"\x02", suffix=b"")
    stream = b"".join(fmt.encode(i, b"\x03") for i in ids)
    decoder = LineDecoder(b"\x03")
    lines: list[bytes] = []
    last = 0
    for cut in [*sorted(c % (len(stream) + 1) for c in cuts), len(stream)]:
        lines.extend(decoder.feed(stream[last:cut]))
        last = cut
    assert [fmt.classify(line) for line in lines] == [(LineKind.TAG, i) for i in ids]


@pytest.mark.parametrize(
    "line, kind, text",
    [
        (b"xTE004\r", LineKind.TAG, "E004"),
        (b"E004", LineKind.NOISE, "E004"),  # the prefix is missing
        (b"NAK #03", LineKind.ERROR, "NAK #03"),
        (b"NOREAD", LineKind.NO_TAG, "NOREAD"),
        (b"xT\xfe\xff", LineKind.NOISE, "xT\\xfe\\xff"),
        (b"xT", LineKind.NOISE, "xT"),
    ],
)
def test_classify(line: bytes, kind: LineKind, text: str) -> None:
    fmt = LineFormat(prefix=b"xT", no_tag=b"NOREAD")
    assert fmt.classify(line) == (kind, text)
