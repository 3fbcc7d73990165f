"""Register maps: the shipped ones load and are complete; malformed ones are named errors."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest
import yaml
from plc_helpers import MODBUS_MAP, S7_MAP

from edge.errors import PlcMapError
from edge.plc.regmap import (
    MODBUS_MAX_READ,
    REQUIRED_FIELDS,
    REQUIRED_SLOT_FIELDS,
    RegisterMap,
    load_map,
    notes,
    parse_map,
    read_windows,
)


def raw(path: Path) -> dict[str, Any]:
    data: dict[str, Any] = yaml.safe_load(path.read_text())
    return data


@pytest.mark.parametrize("path", [MODBUS_MAP, S7_MAP], ids=["modbus", "s7"])
def test_shipped_maps_have_every_required_field_and_20_slots(path: Path) -> None:
    m = load_map(path)
    assert m.slot_count >= 20
    for name in REQUIRED_FIELDS:
        assert name in m
    for i in range(m.slot_count):
        for name in REQUIRED_SLOT_FIELDS:
            assert f"parcels[{i}].{name}" in m
    assert {f.name for f in m.owned_by_plc()} == {"trigger", "job_id", "picked", "fault_reset"}
    assert all(f.description for f in m.fields)


def test_flattened_json_has_the_spec_keys(modbus_map: RegisterMap, s7_map: RegisterMap) -> None:
    d = json.loads(json.dumps(modbus_map.to_dict()))
    assert d["protocol"] == "modbus" and d["unit_id"] == 1
    hb = next(f for f in d["fields"] if f["name"] == "heartbeat")
    assert {
        k: hb[k] for k in ("table", "address", "type", "scale", "unit", "access", "word_order")
    } == {
        "table": "holding",
        "address": 0,
        "type": "uint16",
        "scale": 1,
        "unit": "",
        "access": "read",
        "word_order": "big",
    }
    x = next(f for f in d["fields"] if f["name"] == "parcels[0].x")
    assert (x["type"], x["scale"], x["unit"]) == ("int32", 0.1, "mm")
    s = s7_map.to_dict()
    trig = next(f for f in s["fields"] if f["name"] == "trigger")
    assert (trig["db"], trig["offset"], trig["bit"], trig["type"]) == (100, 0, 0, "bool")
    assert "address" not in trig and "table" not in trig
    pid = next(f for f in s["fields"] if f["name"] == "pallet_id")
    assert pid["length"] == 32


def test_read_windows_cover_every_field_unsplit(modbus_map: RegisterMap) -> None:
    windows = read_windows(modbus_map)
    assert len(windows) > 1  # 20 slots do not fit one read: the torn-read case is real
    assert all(1 <= n <= MODBUS_MAX_READ for _, n in windows)
    for f in modbus_map.fields:
        inside = [a <= f.address and f.address + f.registers <= a + n for a, n in windows]
        assert sum(inside) == 1, f.name
    header = modbus_map["result_job_id"].address, modbus_map["result_seq"].address
    assert all(windows[0][0] <= a < windows[0][0] + windows[0][1] for a in header)
    (note,) = notes(modbus_map)
    assert "125" in note and "result_seq" in note


def _set(data: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    data = copy.deepcopy(data)
    node: Any = data
    keys = path.split(".")
    for k in keys[:-1]:
        node = node[int(k)] if k.isdigit() else node[k]
    last = keys[-1]
    if value is _DELETE:
        del node[int(last) if last.isdigit() else last]
    elif last.isdigit():
        node[int(last)] = value
    else:
        node[last] = value
    return data


_DELETE = object()

MODBUS_CASES = [
    ("fields.0.color", "red", r"fields\[0\] \(heartbeat\): unknown key\(s\) \['color'\]"),
    ("fields.5.address", 11, r"job_id \(address 11\) overlaps trigger|trigger \(address 11\)"),
    ("fields.0.type", "int64", r"fields\[0\] \(heartbeat\): type: must be one of"),
    ("fields.9.access", "write", r"fields\[9\] \(result_job_id\): access: must be 'read'"),
    ("fields.5.access", "read", r"fields\[5\] \(trigger\): access: must be 'write'"),
    ("fields.0.name", "hartbeat", r"fields\[0\] \(hartbeat\): unknown field name"),
    ("fields.0", _DELETE, r"missing required field\(s\) \['heartbeat'\]"),
    ("fields.11.scale", 0, r"fields\[11\] \(verdict\): scale: must be a positive number"),
    ("fields.11.address", -1, r"fields\[11\] \(verdict\): address: must be in"),
    ("fields.11.address", "22", r"fields\[11\] \(verdict\): address: must be a whole number"),
    ("fields.16.length", 0, r"fields\[16\] \(pallet_id\): length: must be in"),
    ("fields.5.bit", 0, r"fields\[5\] \(trigger\): key\(s\) \['bit'\] not allowed for modbus"),
    ("slots.fields.2.offset", 9, r"slots.fields \(x\): ends at 11, beyond the slot's stride 10"),
    ("slots.fields.0", _DELETE, r"slots.fields: missing required field\(s\) \['index'\]"),
    ("slots.count", 0, r"slots.count: must be in \[1, 255\]"),
    ("slots.stride", 5, r"beyond the slot's stride 5"),
    ("slots.address", 40, r"pallet_id \(address 28\)|overlaps"),
    ("protocol", "profinet", r"protocol: must be modbus or s7"),
    ("word_order", "middle", r"word_order: must be big or little"),
    ("unit_id", 0, r"unit_id: must be in \[1, 255\]"),
    ("db", 1, r"key\(s\) \['db'\] not allowed for modbus"),
]


@pytest.mark.parametrize(
    ("path", "value", "message"),
    MODBUS_CASES,
    ids=[c[0] + "=" + str(c[1] if c[1] is not _DELETE else "deleted") for c in MODBUS_CASES],
)
def test_malformed_modbus_map_names_file_and_field(path: str, value: Any, message: str) -> None:
    data = _set(raw(MODBUS_MAP), path, value)
    with pytest.raises(PlcMapError, match=message) as info:
        parse_map(data, "maps/bad.yaml")
    assert str(info.value).startswith("maps/bad.yaml: ")


S7_CASES = [
    (
        "fields.4.offset",
        0,
        r"heartbeat \(offset 0\) overlaps trigger \(offset 0 bit 0\): keep "
        r"PLC-owned and appliance-owned data in separate bytes",
    ),
    ("fields.2.offset", 3, r"job_id\): offset: a uint16 starts at an even byte"),
    ("fields.1.bit", 0, r"fault_reset \(offset 0 bit 0\) overlaps trigger"),
    ("fields.0.bit", 8, r"trigger\): bit: must be in \[0, 7\]"),
    ("db", 0, r"db: must be in \[1, 65535\]"),
    ("word_order", "little", r"S7 is big-endian"),
    ("slots.offset", 62, r"parcels\[0\].index \(offset 62\) overlaps pallet_id"),
]


@pytest.mark.parametrize(
    ("path", "value", "message"), S7_CASES, ids=[c[0] + "=" + str(c[1]) for c in S7_CASES]
)
def test_malformed_s7_map_names_file_and_field(path: str, value: Any, message: str) -> None:
    data = _set(raw(S7_MAP), path, value)
    with pytest.raises(PlcMapError, match=message):
        parse_map(data, "maps/bad-s7.yaml")


def test_s7_pose_at_odd_offset_is_refused() -> None:
    data = _set(raw(S7_MAP), "slots.fields.2.offset", 5)
    with pytest.raises(PlcMapError, match=r"slots.fields\[2\] \(x\): offset: a float32"):
        parse_map(data, "s7.yaml")


def test_unreadable_and_invalid_files_name_the_file(tmp_path: Path) -> None:
    with pytest.raises(PlcMapError, match=r"nope.yaml: cannot read register map"):
        load_map(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("fields: [unclosed\n")
    with pytest.raises(PlcMapError, match=r"bad.yaml: not valid YAML"):
        load_map(bad)
    bad.write_text("- just a list\n")
    with pytest.raises(PlcMapError, match=r"bad.yaml: a register map must be a mapping"):
        load_map(bad)


def test_appliance_fields_are_never_bits() -> None:
    """The appliance writes whole bytes only, so it can never clobber a PLC bit."""
    from edge.plc.regmap import APPLIANCE_FIELDS, SLOT_FIELDS

    assert all("bool" not in types for types in (*APPLIANCE_FIELDS.values(), *SLOT_FIELDS.values()))


def test_duplicate_names_are_refused() -> None:
    data = raw(MODBUS_MAP)
    data["fields"].append(dict(data["fields"][0], address=9))
    with pytest.raises(PlcMapError, match=r"duplicate name\(s\) \['heartbeat'\]"):
        parse_map(data, "dup.yaml")
