"""Sans-I/O codecs: the facts file's check vectors, round trips, and fuzzed garbage."""

from __future__ import annotations

import contextlib

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from edge.errors import RfidError
from edge.rfid import chafon, feig
from edge.rfid.framing import crc16_mcrf4xx, crc_ok, with_crc

FUZZ = settings(max_examples=150, deadline=None)

# ---------------------------------------------------------------- check vectors (rfid.md)


def h(text: str) -> bytes:
    return bytes.fromhex(text)


CAPTURED = h("13 00 01 03 01 0C 00 00 00 00 00 00 00 00 00 00 03 13 3F 39")


def test_crc_standard_check_value() -> None:
    assert crc16_mcrf4xx(b"123456789") == 0x6F91


@pytest.mark.parametrize(
    "body, frame",
    [
        ("04 00 01", "04 00 01 DB 4B"),
        ("04 FF 01", "04 FF 01 1B B4"),
        ("05 00 01 FB", "05 00 01 FB F2 3D"),
        ("07 FF B0 01 00", "07 FF B0 01 00 1C 56"),
        (CAPTURED[:-2].hex(), CAPTURED.hex()),
    ],
)
def test_crc_vectors(body: str, frame: str) -> None:
    assert with_crc(h(body)) == h(frame)
    assert crc16_mcrf4xx(h(frame)) == 0


def test_chafon_commands_match_vectors() -> None:
    assert chafon.encode_command(chafon.CMD_INVENTORY) == h("04 00 01 DB 4B")
    assert chafon.encode_command(chafon.CMD_INVENTORY, address=chafon.BROADCAST) == h(
        "04 FF 01 1B B4"
    )


def test_chafon_captured_response() -> None:
    [frame] = chafon.response_scanner().feed(CAPTURED)
    response = chafon.decode_response(frame)
    assert (response.address, response.command, response.status) == (0, 1, 3)
    assert chafon.parse_inventory(response.data) == (h("00000000000000000000 0313"),)


def test_chafon_no_tag_vector() -> None:
    [frame] = chafon.response_scanner().feed(h("05 00 01 FB F2 3D"))
    assert chafon.decode_response(frame) == chafon.Response(0, 1, chafon.STATUS_NO_TAG, b"")


def test_feig_inventory_request_vector() -> None:
    assert feig.inventory_request(feig.BROADCAST) == h("07 FF B0 01 00 1C 56")
    assert feig.inventory_request(0, more=True)[3:5] == h("01 80")


def test_chafon_reader_info_round_trip() -> None:
    info = chafon.ReaderInfo((3, 1), chafon.TYPE_UHFREADER18, 2, 0x3E, 0, 0x1E, 0x0A)
    assert chafon.parse_reader_info(chafon.encode_reader_info(info)) == info
    assert info.type_name == "UHFReader18"


# ---------------------------------------------------------------- round trips

byte = st.integers(0, 255)
epc = st.binary(min_size=1, max_size=32)


@given(address=byte, command=byte, status=byte, data=st.binary(max_size=250))
@FUZZ
def test_chafon_response_round_trip(address: int, command: int, status: int, data: bytes) -> None:
    response = chafon.Response(address, command, status, data)
    [frame] = chafon.response_scanner().feed(chafon.encode_response(response))
    assert chafon.decode_response(frame) == response


@given(address=byte, command=byte, data=st.binary(max_size=251))
@FUZZ
def test_chafon_command_round_trip(address: int, command: int, data: bytes) -> None:
    [frame] = chafon.command_scanner().feed(chafon.encode_command(command, data, address))
    assert chafon.decode_command(frame) == chafon.Command(address, command, data)


@given(st.lists(epc, max_size=6))
@FUZZ
def test_chafon_inventory_round_trip(epcs: list[bytes]) -> None:
    assert chafon.parse_inventory(chafon.encode_inventory(epcs)) == tuple(epcs)


@given(address=byte, command=byte, status=byte, data=st.binary(max_size=400))
@FUZZ
def test_feig_response_round_trip_standard_and_advanced(
    address: int, command: int, status: int, data: bytes
) -> None:
    response = feig.Response(address, command, status, data)
    encoded = feig.encode_response(response)
    assert (encoded[0] == feig.STX) == (len(encoded) > 255)
    [frame] = feig.response_scanner().feed(encoded)
    assert feig.decode_response(frame) == response


@given(address=byte, command=byte, data=st.binary(max_size=300))
@FUZZ
def test_feig_request_round_trip(address: int, command: int, data: bytes) -> None:
    [frame] = feig.request_scanner().feed(feig.encode_request(command, data, address))
    assert feig.decode_request(frame) == feig.Request(address, command, data)


transponder = st.one_of(
    st.builds(feig.Transponder, st.integers(0, 0x7F), st.binary(min_size=8, max_size=8), byte),
    st.builds(feig.Transponder, st.integers(0x80, 0xFF), epc, byte),
)


@given(st.lists(transponder, max_size=6))
@FUZZ
def test_feig_inventory_round_trip(records: list[feig.Transponder]) -> None:
    assert feig.parse_inventory(feig.encode_inventory(records)) == tuple(records)


# ---------------------------------------------------------------- garbage and splits


@given(
    before=st.binary(max_size=40),
    after=st.binary(max_size=40),
    cuts=st.lists(st.integers(0, 200), max_size=6),
    epcs=st.lists(epc, min_size=1, max_size=3),
)
@FUZZ
def test_scanner_finds_the_frame_in_garbage_and_pieces(
    before: bytes, after: bytes, cuts: list[int], epcs: list[bytes]
) -> None:
    frame = chafon.encode_response(chafon.Response(0, 1, 1, chafon.encode_inventory(epcs)))
    stream = before + frame + after
    scanner = chafon.response_scanner()
    found: list[bytes] = []
    last = 0
    for cut in [*sorted(c % (len(stream) + 1) for c in cuts), len(stream)]:
        found.extend(scanner.feed(stream[last:cut]))
        last = cut
    assert frame in found
    assert all(crc_ok(f) for f in found)


@given(st.binary(max_size=300))
@FUZZ
def test_garbage_yields_only_crc_valid_frames_and_clean_errors(noise: bytes) -> None:
    for scanner, decode in (
        (chafon.response_scanner(), chafon.decode_response),
        (feig.response_scanner(), feig.decode_response),
    ):
        for frame in scanner.feed(noise):
            assert crc_ok(frame)
            try:
                response = decode(frame)
            except RfidError:
                continue
            for parse in (chafon.parse_inventory, feig.parse_inventory):
                with contextlib.suppress(RfidError):
                    parse(response.data)


@given(st.binary(max_size=64))
@FUZZ
def test_inventory_parsers_reject_malformed_data_cleanly(data: bytes) -> None:
    for parse, encode in (
        (chafon.parse_inventory, chafon.encode_inventory),
        (feig.parse_inventory, feig.encode_inventory),
    ):
        try:
            parsed = parse(data)
        except RfidError:
            continue
        assert encode(parsed) == data  # whatever parses is exactly what was sent


def test_bad_crc_frame_is_never_emitted() -> None:
    good = chafon.encode_response(chafon.Response(0, 1, 1, chafon.encode_inventory([b"\x01" * 12])))
    bad = good[:-1] + bytes([good[-1] ^ 1])
    scanner = chafon.response_scanner()
    assert scanner.feed(bad) == []
    assert scanner.rejected >= 1
    assert "CRC" in scanner.diagnose()
    assert scanner.feed(good) == [good]


def test_incomplete_frame_is_diagnosed() -> None:
    scanner = chafon.response_scanner()
    assert scanner.feed(CAPTURED[:7]) == []
    assert scanner.diagnose() == "incomplete frame: 7 of 20 bytes"
    assert scanner.feed(CAPTURED[7:]) == [CAPTURED]


def test_scanner_buffer_is_bounded() -> None:
    scanner = chafon.response_scanner()
    scanner.feed(b"\xff" * 5000)
    assert scanner.pending <= 2048


@pytest.mark.parametrize(
    "data, message",
    [
        (b"", "without a tag count"),
        (h("02 03 AA BB CC"), "ends before tag 2"),
        (h("01 05 AA"), "claims 5 bytes"),
        (h("01 01 AA BB"), "1 bytes after"),
    ],
)
def test_chafon_inventory_errors(data: bytes, message: str) -> None:
    with pytest.raises(RfidError, match=message):
        chafon.parse_inventory(data)
