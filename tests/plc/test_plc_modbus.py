"""The Modbus TCP server against real peers over loopback: pymodbus's client and mbpoll."""

from __future__ import annotations

import dataclasses
import re
import shutil
import socket
import struct
import subprocess
import threading
import time
from collections.abc import Callable, Iterator

import pytest
import yaml
from plc_helpers import FAST, MODBUS_MAP, Cell, detection
from pymodbus.client import ModbusTcpClient
from pymodbus.client.mixin import ModbusClientMixin

from edge.errors import FaultCode, PlcInitError
from edge.peers.robot import ModbusRobot, RobotError
from edge.plc.codec import registers_to_bytes
from edge.plc.codes import RequestError, SlotStatus, StateCode, VerdictCode
from edge.plc.config import PlcConfig
from edge.plc.doc import map_markdown
from edge.plc.handshake import PickedReport, PlcBack, PlcLost, TriggerRequest
from edge.plc.link import PlcLink
from edge.plc.modbus import ModbusServerLink
from edge.plc.regmap import RegisterMap, read_windows
from edge.result import Detection, ParcelResult, Verdict

DT = ModbusClientMixin.DATATYPE


@pytest.fixture
def link_with(modbus_map: RegisterMap) -> Iterator:  # type: ignore[type-arg]
    """``link_with(**config)`` -> a started, ready link (closed after the test)."""
    links: list[ModbusServerLink] = []

    def make(**kw: object) -> ModbusServerLink:
        config = PlcConfig(bind_host="127.0.0.1", port=0, **{**FAST, **kw})  # type: ignore[arg-type]
        link = ModbusServerLink(modbus_map, config)
        links.append(link)
        link.start()
        link.ready()
        return link

    yield make
    for link in links:
        link.close()


def test_robot_cycle_trigger_result_picked(cell: Cell, robot: ModbusRobot) -> None:
    assert isinstance(cell.link, PlcLink)
    result = robot.request(1)
    block = result.block
    assert (result.job_id, result.seq) == (1, 1)
    assert block.verdict is VerdictCode.OK and block.reason_code == 1
    assert block.pallet_id == "EPAL-000123"
    assert [(s.index, s.status, s.x, s.y, s.z) for s in block.slots] == [
        (1, SlotStatus.PICK, 0.0, -50.0, 900.0),
        (2, SlotStatus.PICK, 100.0, -49.0, 900.0),
        (3, SlotStatus.PICK, 200.0, -48.0, 900.0),
    ]
    assert [s.yaw for s in block.slots] == pytest.approx([0.0, 1.5, 3.0])
    assert robot.read("trigger") is False
    for s in block.slots:
        robot.report_picked(s.index)
    assert [(e.job_id, e.parcel_id) for e in cell.picked()] == [(1, "P0"), (1, "P1"), (1, "P2")]
    assert robot.request(2).seq == 2
    assert robot.read("state") == StateCode.READY


def test_writes_to_appliance_fields_are_refused_with_exception_2(
    cell: Cell, robot: ModbusRobot, modbus_map: RegisterMap
) -> None:
    robot.request(1)
    before = robot.read_image()
    for name in (
        "heartbeat",
        "state",
        "result_job_id",
        "result_seq",
        "verdict",
        "parcels[0].status",
        "parcels[19].yaw",
    ):
        f = modbus_map[name]
        with pytest.raises(RobotError) as info:
            robot.write_registers(f.address, [7] * f.registers)
        assert info.value.exception_code == 2, name
    with pytest.raises(RobotError) as info:  # trigger..fault_reset and one register more
        robot.write_registers(10, [0, 5, 0, 0, 9])
    assert info.value.exception_code == 2
    with pytest.raises(RobotError) as info:  # an unused register
        robot.write_registers(7, [1])
    assert info.value.exception_code == 2
    after = robot.read_image()
    ignore = {"heartbeat", "cycle_time_ms"}
    for f in modbus_map.fields:
        if f.name not in ignore:
            assert after[f.byte_offset : f.end] == before[f.byte_offset : f.end], f.name


def test_bool_registers_take_only_0_or_1(cell: Cell, robot: ModbusRobot) -> None:
    with pytest.raises(RobotError) as info:
        robot.write_registers(10, [2])
    assert info.value.exception_code == 3
    assert robot.read("trigger") is False
    assert not [e for e in cell.events if isinstance(e, TriggerRequest)]


def test_other_unit_ids_and_function_codes_get_clean_exceptions(
    modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    with ModbusTcpClient("127.0.0.1", port=modbus_link.port, timeout=2, retries=0) as client:
        rr = client.read_holding_registers(0, count=2, device_id=7)
        assert rr.isError() and rr.exception_code == 11
        rr = client.read_input_registers(0, count=2, device_id=1)
        assert rr.isError() and rr.exception_code == 1
        rr = client.read_coils(0, count=2, device_id=1)
        assert rr.isError() and rr.exception_code == 1
        rr = client.read_holding_registers(0, count=2, device_id=1)
        assert not rr.isError() and rr.registers[1] == StateCode.READY
        rr = client.read_holding_registers(modbus_map.size // 2 - 1, count=2, device_id=1)
        assert rr.isError() and rr.exception_code == 2  # past the map's end


def test_allow_list_closes_other_clients(link_with, modbus_map: RegisterMap) -> None:  # type: ignore[no-untyped-def]
    closed = link_with(allow=("192.0.2.7",))
    with (
        ModbusRobot(modbus_map, "127.0.0.1", closed.port, timeout=0.5) as r,
        pytest.raises(RobotError),
    ):
        r.read("state")
    opened = link_with(allow=("127.0.0.0/8",))
    with ModbusRobot(modbus_map, "127.0.0.1", opened.port) as r:
        assert r.read("state") == StateCode.READY


def test_port_in_use_is_a_clear_init_error(
    modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    config = PlcConfig(bind_host="127.0.0.1", port=modbus_link.port, timeout_s=2.0)
    other = ModbusServerLink(modbus_map, config)
    with pytest.raises(PlcInitError, match=rf"cannot listen on 127.0.0.1:{modbus_link.port}"):
        other.start()
    other.close()


def test_client_disconnect_mid_read_leaves_the_server_serving(
    cell: Cell, robot: ModbusRobot, modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    robot.request(1)
    request = struct.pack(">HHHBBHH", 1, 0, 6, 1, 3, 0, 125)  # read 125 registers, unit 1
    for cut in (len(request), 5):  # a whole request, and half of one
        with socket.create_connection(("127.0.0.1", modbus_link.port), timeout=2) as s:
            s.sendall(request[:cut])
    with ModbusRobot(modbus_map, "127.0.0.1", modbus_link.port) as other:
        other.read_registers(0, 60)
        other.client.close()  # gone between the reads of one result
    result = robot.read_result()
    assert result is not None and result.job_id == 1
    assert robot.request(2).job_id == 2


def test_nonsense_job_ids_are_refused_never_answered_ok(cell: Cell, robot: ModbusRobot) -> None:
    robot.write_field("job_id", 0)
    robot.write_field("trigger", True)
    robot.wait_for(
        ["request_error"],
        lambda v: v["request_error"] == RequestError.JOB_ID_ZERO,
        3.0,
        "request_error 261",
    )
    robot.write_field("trigger", False)
    assert robot.read("result_job_id") == 0
    robot.request(5)
    _until(lambda: not cell.link.last_request.trigger)  # the appliance saw the drop
    robot.write_field("trigger", True)  # job_id is still 5: a repeat
    values = robot.wait_for(
        ["request_error", "result_job_id", "verdict"],
        lambda v: v["request_error"] == RequestError.JOB_ID_REPEATED,
        3.0,
        "request_error 262",
    )
    assert values["result_job_id"] == 0 and values["verdict"] == VerdictCode.NONE
    robot.write_field("trigger", False)
    assert [e.job_id for e in cell.events if isinstance(e, TriggerRequest)] == [5]
    assert robot.request(6).block.verdict is VerdictCode.OK


def test_nonsense_picked_indices_are_refused(cell: Cell, robot: ModbusRobot) -> None:
    robot.request(1)
    for index, error in ((17, RequestError.PICKED_UNKNOWN), (4, RequestError.PICKED_UNKNOWN)):
        robot.write_field("picked", index)
        robot.wait_for(
            ["request_error"],
            lambda v, e=error: v["request_error"] == e,
            3.0,
            f"request_error {error}",
        )
        robot.write_field("picked", 0)
    robot.report_picked(2)
    robot.write_field("picked", 2)
    robot.wait_for(
        ["request_error"], lambda v: v["request_error"] == RequestError.PICKED_TWICE, 3.0, "267"
    )
    robot.write_field("picked", 0)
    assert [e.index for e in cell.picked()] == [2]


def test_nok_result_releases_nothing(modbus_link: ModbusServerLink, robot: ModbusRobot) -> None:
    cell = Cell(modbus_link, answer=lambda job: detection(2, Verdict.NOK, parcel="P1")).start()
    try:
        block = robot.request(1).block
        assert (block.verdict, block.reason_code, block.reason_parcel) == (VerdictCode.NOK, 101, 2)
        assert {s.status for s in block.slots} == {SlotStatus.FOUND}
        with pytest.raises(RobotError, match="picked_ack 1"):
            robot.report_picked(1, timeout=0.5)
        assert robot.read("request_error") == RequestError.PICKED_UNKNOWN
    finally:
        cell.close()


def test_unencodable_result_is_answered_as_a_fault(
    modbus_link: ModbusServerLink, robot: ModbusRobot
) -> None:
    far = Detection("P", Verdict.OK, (), (ParcelResult("A", True, True, 3e8, 0, 900, 0),))
    errors: list[Exception] = []

    def answer(job: int) -> None:
        try:
            modbus_link.publish(job, far)
        except Exception as err:  # noqa: BLE001 - recorded for the assertion below
            errors.append(err)

    cell = Cell(modbus_link, answer=answer).start()  # type: ignore[arg-type]
    try:
        block = robot.request(1).block
    finally:
        cell.close()
    assert (block.verdict, block.reason_code, block.slots) == (VerdictCode.FAULT, 272, ())
    assert "parcels[0].x" in str(errors[0])


def test_trigger_held_forever(link_with, modbus_map: RegisterMap) -> None:  # type: ignore[no-untyped-def]
    link = link_with(trigger_hold_s=0.3)
    cell = Cell(link).start()
    try:
        with ModbusRobot(modbus_map, "127.0.0.1", link.port) as robot:
            robot.request(1, drop=False)
            robot.wait_for(
                ["request_error"],
                lambda v: v["request_error"] == RequestError.TRIGGER_HELD,
                5.0,
                "265",
            )
            h1 = robot.read("heartbeat")
            robot.wait_for(["heartbeat"], lambda v: v["heartbeat"] != h1, 5.0, "heartbeat")
            assert [e.job_id for e in cell.events if isinstance(e, TriggerRequest)] == [1]
            robot.write_field("trigger", False)
            robot.wait_for(["request_error"], lambda v: v["request_error"] == 0, 5.0, "cleared")
            assert robot.request(3).job_id == 3
    finally:
        cell.close()


def test_fault_answers_requests_until_reset_and_recovery(cell: Cell, robot: ModbusRobot) -> None:
    cell.link.fault(FaultCode.CAMERA_LOST)
    robot.wait_for(["state", "fault_code"], lambda v: v["state"] == StateCode.FAULT, 5.0, "fault")
    assert robot.read("fault_code") == 211
    block = robot.request(1).block
    assert (block.verdict, block.reason_code, block.slots) == (VerdictCode.FAULT, 211, ())
    with pytest.raises(RobotError, match="state != fault"):
        robot.fault_reset(timeout=0.5)  # the cause is still there: it stays faulted
    _until(lambda: not cell.link.last_request.fault_reset)  # the release was seen
    cell.recovered.set()
    assert robot.fault_reset() == StateCode.READY
    assert robot.read("fault_code") == 0
    assert robot.request(2).block.verdict is VerdictCode.OK


def test_heartbeat_stops_within_2_s_when_the_cycle_stops(cell: Cell, robot: ModbusRobot) -> None:
    seen = {robot.read("heartbeat")}
    deadline = time.monotonic() + 5.0
    while len(seen) < 3 and time.monotonic() < deadline:
        time.sleep(0.05)
        seen.add(robot.read("heartbeat"))
    assert len(seen) >= 3  # it moves while the cycle runs
    cell.beating.clear()  # the cycle still polls, but makes no progress
    time.sleep(0.3)
    frozen = robot.read("heartbeat")
    for _ in range(10):
        time.sleep(0.2)
        assert robot.read("heartbeat") == frozen
    assert robot.read("state") == StateCode.READY  # the state alone would not tell


def test_plc_lost_and_back(link_with, modbus_map: RegisterMap) -> None:  # type: ignore[no-untyped-def]
    link = link_with(peer_timeout_s=0.3)
    cell = Cell(link).start()
    try:
        cell.wait_event(PlcLost)
        with ModbusRobot(modbus_map, "127.0.0.1", link.port) as robot:
            robot.read("state")
            cell.wait_event(PlcBack)
    finally:
        cell.close()


def stamped(tag: str) -> Callable[[int], Detection]:
    """Answers whose every value says their job: result k has 20 slots at x = k, pallet TAG-k."""

    def answer(job: int) -> Detection:
        parcels = tuple(
            ParcelResult(f"P{i}", True, True, float(job), 10.0 * i, 900.0, 0.0) for i in range(20)
        )
        return Detection(f"{tag}-{job}", Verdict.OK, (), parcels)

    return answer


def requests_until_stopped(
    regmap: RegisterMap, port: int
) -> tuple[threading.Event, threading.Thread]:
    """A PLC requesting job after job from a thread until the event is set."""
    stop = threading.Event()

    def writer() -> None:
        with ModbusRobot(regmap, "127.0.0.1", port) as plc:
            job = 1
            while not stop.is_set():
                plc.request(job)
                job += 1

    thread = threading.Thread(target=writer, daemon=True)
    thread.start()
    return stop, thread


def test_torn_reads_are_always_detected_through_result_seq(
    modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    """A poller reading while results change: every mix of two results is caught."""

    cell = Cell(modbus_link, answer=stamped("TORN")).start()
    stop, thread = requests_until_stopped(modbus_map, modbus_link.port)
    mixed = accepted = 0
    try:
        with ModbusRobot(modbus_map, "127.0.0.1", modbus_link.port, window_pause_s=0.003) as poller:
            deadline = time.monotonic() + 20.0
            while (mixed < 5 or accepted < 5) and time.monotonic() < deadline:
                image = poller.read_image()
                after = poller.read_fields(["result_job_id", "result_seq"])
                values = {f.name: _decode(image, f) for f in modbus_map.fields}
                if values["result_job_id"] == 0:
                    continue
                stamps = {values[f"parcels[{i}].x"] for i in range(20)}
                stamps.add(float(str(values["pallet_id"]).removeprefix("TORN-")))
                consistent = after["result_seq"] == values["result_seq"]  # seq alone
                if len(stamps) > 1:
                    mixed += 1
                    assert not consistent, f"a mix passed the result_seq check: {stamps}"
                elif consistent:
                    accepted += 1
                    assert stamps == {float(values["result_job_id"])}
    finally:
        stop.set()
        thread.join(10.0)
        cell.close()
    assert mixed >= 5 and accepted >= 5, (mixed, accepted)


def test_one_read_never_sees_part_of_an_answer(
    modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    """A poller reading one window (header, pallet id, first slots) as fast as it can while
    results change: each read shows one whole state, never a step half applied."""

    window = read_windows(modbus_map)[0]
    inside = [f for f in modbus_map.fields if f.address + f.registers <= sum(window)]
    slots = [f for f in inside if f.name.startswith("parcels[") and f.name.endswith("].x")]
    assert len(slots) >= 5  # the window holds the header and several slots
    cell = Cell(modbus_link, answer=stamped("ONE")).start()
    stop, thread = requests_until_stopped(modbus_map, modbus_link.port)
    busy, jobs = 0, set()
    try:
        with ModbusRobot(modbus_map, "127.0.0.1", modbus_link.port) as poller:
            deadline = time.monotonic() + 20.0
            while (busy < 3 or len(jobs) < 100) and time.monotonic() < deadline:
                image = registers_to_bytes(poller.read_registers(*window))
                values = {f.name: _decode(image, f) for f in inside}
                job = values["result_job_id"]
                if job == 0:  # busy (or before the first answer): no result at all
                    busy += 1
                    assert values["verdict"] == 0, f"a result without its job id: {values}"
                    continue
                jobs.add(job)
                stamps = {values[f.name] for f in slots}
                whole = stamps == {float(job)} and values["pallet_id"] == f"ONE-{job}"
                assert whole, f"job {job}'s header over another block: {values}"
                assert values["state"] == StateCode.READY and values["verdict"] == 1, values
    finally:
        stop.set()
        thread.join(10.0)
        cell.close()
    assert busy >= 3 and len(jobs) >= 100, (busy, len(jobs))  # enough changes were seen


def _until(condition, timeout: float = 5.0) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, "condition not met in time"
        time.sleep(0.01)


def _decode(image: bytes, f):  # type: ignore[no-untyped-def]
    from edge.plc.codec import decode

    return decode(image, f)


# ----------------------------------------------------------------- the documented addresses

KNOWN = detection(3, pallet_id="EPAL-DOC-42")


def _table_rows(markdown: str) -> dict[str, tuple[int, int, str, float]]:
    rows = {}
    for line in markdown.splitlines():
        m = re.match(r"\| (\d+)(?:–(\d+))? \| `([^`]+)` \| ([a-z0-9()]+) \| ([\d.]+) \|", line)
        if m:
            first = int(m.group(1))
            last = int(m.group(2) or first)
            rows[m.group(3)] = (first, last - first + 1, m.group(4), float(m.group(5)))
    return rows


def _yaml_addresses() -> dict[str, tuple[int, str, float]]:
    data = yaml.safe_load(MODBUS_MAP.read_text())
    out = {f["name"]: (f["address"], f["type"], float(f.get("scale", 1))) for f in data["fields"]}
    slots = data["slots"]
    for i in range(slots["count"]):
        for f in slots["fields"]:
            out[f"parcels[{i}].{f['name']}"] = (
                slots["address"] + i * slots["stride"] + f["offset"],
                f["type"],
                float(f.get("scale", 1)),
            )
    return out


def _expected(job: int) -> dict[str, object]:
    values: dict[str, object] = {
        "state": 1,
        "fault_code": 0,
        "request_error": 0,
        "picked_ack": 0,
        "trigger": 0,
        "job_id": job,
        "picked": 0,
        "fault_reset": 0,
        "result_job_id": job,
        "result_seq": 1,
        "verdict": 1,
        "reason_code": 1,
        "reason_parcel": 0,
        "parcel_count": 3,
        "pallet_id": "EPAL-DOC-42",
    }
    for i in range(20):
        p = KNOWN.parcels[i] if i < 3 else None
        values[f"parcels[{i}].index"] = i + 1 if p else 0
        values[f"parcels[{i}].status"] = 1 if p else 0
        for axis, attr in (("x", "x_mm"), ("y", "y_mm"), ("z", "z_mm"), ("yaw", "yaw_deg")):
            values[f"parcels[{i}].{axis}"] = getattr(p, attr) if p else 0.0
    return values


def test_every_field_read_by_its_documented_address(
    modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    """The markdown table, the YAML and the live server agree on every field."""
    table = _table_rows(map_markdown(modbus_map, ["fields"]))
    yml = _yaml_addresses()
    assert set(table) == set(yml) == {f.name for f in modbus_map.fields}
    cell = Cell(modbus_link, answer=lambda job: KNOWN).start()
    try:
        with ModbusRobot(modbus_map, "127.0.0.1", modbus_link.port) as robot:
            robot.request(42)
            cell.beating.clear()
            time.sleep(0.2)
            client = robot.client
            expected = _expected(42)
            for name, (address, count, ftype, scale) in table.items():
                assert (address, ftype.split("(")[0], scale) == yml[name], name
                rr = client.read_holding_registers(address, count=count, device_id=1)
                assert not rr.isError(), name
                if ftype.startswith("string"):
                    raw = ModbusClientMixin.convert_from_registers(rr.registers, DT.STRING)
                    assert str(raw).rstrip("\x00") == expected[name]
                    continue
                dtype = {
                    "bool": DT.UINT16,
                    "uint16": DT.UINT16,
                    "int16": DT.INT16,
                    "uint32": DT.UINT32,
                    "int32": DT.INT32,
                    "float32": DT.FLOAT32,
                }[ftype]
                raw = ModbusClientMixin.convert_from_registers(
                    rr.registers, dtype, word_order="big"
                )
                value = raw * scale  # type: ignore[operator]
                if name == "heartbeat":
                    assert value >= 1
                elif name == "cycle_time_ms":
                    assert 0 <= value < 60000
                else:
                    assert value == pytest.approx(expected[name], abs=scale / 2), name
            for name in ("job_id", "trigger", "picked", "fault_reset"):  # the PLC's addresses
                address = table[name][0]
                rr = client.write_register(address, 0, device_id=1)
                assert not rr.isError(), name
    finally:
        cell.close()


# ----------------------------------------------------------------- mbpoll, an independent client

MBPOLL = shutil.which("mbpoll")


def mbpoll(port: int, *args: str) -> subprocess.CompletedProcess[str]:
    assert MBPOLL is not None
    return subprocess.run(
        [MBPOLL, "-m", "tcp", "-a", "1", "-0", "-1", "-o", "2", "-p", str(port), *args],
        capture_output=True,
        text=True,
        timeout=20,
        check=False,
    )


def mbpoll_read(port: int, address: int, count: int = 1, *opts: str) -> list[int]:
    r = mbpoll(port, "-r", str(address), "-c", str(count), *opts, "127.0.0.1")
    assert r.returncode == 0, r.stderr
    return [int(v) for v in re.findall(r"^\[\d+\]:\s+(-?\d+)", r.stdout, re.M)]


@pytest.mark.skipif(MBPOLL is None, reason="Debian's mbpoll is not installed (.ci/run installs it)")
def test_mbpoll_drives_the_handshake(
    cell: Cell, modbus_link: ModbusServerLink, modbus_map: RegisterMap
) -> None:
    port = modbus_link.port
    t, j = modbus_map["trigger"].address, modbus_map["job_id"].address
    assert j == t + 1
    r = mbpoll(port, "-r", str(t), "127.0.0.1", "1", "42")  # trigger = 1, job_id = 42
    assert r.returncode == 0, r.stderr
    head = modbus_map["result_job_id"].address
    deadline = time.monotonic() + 10.0
    while mbpoll_read(port, head)[0] != 42:
        assert time.monotonic() < deadline, "no answer for job 42"
        time.sleep(0.05)
    assert mbpoll_read(port, modbus_map["verdict"].address, 4) == [1, 1, 0, 3]
    x1 = modbus_map["parcels[1].x"].address
    assert mbpoll_read(port, x1, 1, "-t", "4:int", "-B") == [1000]  # 100.0 mm at 0.1 mm
    assert mbpoll_read(port, modbus_map["parcels[1].y"].address, 1, "-t", "4:int", "-B") == [-490]
    r = mbpoll(port, "-r", str(modbus_map["result_seq"].address), "127.0.0.1", "9")
    assert r.returncode != 0 and "Illegal data address" in r.stderr
    r = mbpoll(port, "-r", str(t), "127.0.0.1", "0")
    assert r.returncode == 0
    r = mbpoll(port, "-r", str(modbus_map["picked"].address), "127.0.0.1", "2")
    assert r.returncode == 0
    deadline = time.monotonic() + 10.0
    while mbpoll_read(port, modbus_map["picked_ack"].address)[0] != 2:
        assert time.monotonic() < deadline, "no picked_ack"
        time.sleep(0.05)
    assert [e for e in cell.events if isinstance(e, PickedReport)] == [PickedReport(42, 2, "P1")]


def test_config_replace_keeps_validation() -> None:
    with pytest.raises(ValueError, match="allow"):
        dataclasses.replace(PlcConfig(), allow=("not-an-ip",))


# ----------------------------------------------------------------- frames on the wire


def adu(tid: int, pdu: bytes, unit: int = 1, protocol: int = 0) -> bytes:
    return struct.pack(">HHHB", tid, protocol, len(pdu) + 1, unit) + pdu


def recv_adu(sock: socket.socket) -> bytes:
    head = b""
    while len(head) < 6:
        chunk = sock.recv(6 - len(head))
        assert chunk, "connection closed"
        head += chunk
    rest = b""
    length = struct.unpack(">H", head[4:6])[0]
    while len(rest) < length:
        chunk = sock.recv(length - len(rest))
        assert chunk, "connection closed"
        rest += chunk
    return head + rest


READ_STATE = bytes([3, 0, 1, 0, 1])


def test_requests_in_one_segment_are_all_answered_in_order(modbus_link: ModbusServerLink) -> None:
    with socket.create_connection(("127.0.0.1", modbus_link.port), timeout=5) as s:
        s.sendall(
            adu(1, bytes([3, 0, 0, 0, 0])) + adu(2, READ_STATE) + adu(3, bytes([4, 0, 0, 0, 1]))
        )
        answers = [recv_adu(s) for _ in range(3)]
    assert [a[:2] for a in answers] == [b"\x00\x01", b"\x00\x02", b"\x00\x03"]
    assert answers[0][7:] == b"\x83\x03"  # quantity 0: function 3, exception 3
    assert answers[1][7:] == bytes([3, 2, 0, StateCode.READY])
    assert answers[2][7:] == b"\x84\x01"  # input registers are not served


def test_a_request_cut_by_the_segment_waits_for_its_rest(modbus_link: ModbusServerLink) -> None:
    """One segment holds a request and the first bytes of the next: answering the first
    must not lose them (pymodbus empties its receive buffer when it sends)."""
    second = adu(2, READ_STATE)
    with socket.create_connection(("127.0.0.1", modbus_link.port), timeout=5) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.sendall(adu(1, READ_STATE) + second[:4])
        first = recv_adu(s)  # answered: the cut request is in the server's buffer now
        s.sendall(second[4:])
        answer = recv_adu(s)
    assert first[:2] == b"\x00\x01" and first[7:] == bytes([3, 2, 0, StateCode.READY])
    assert answer[:2] == b"\x00\x02" and answer[7:] == bytes([3, 2, 0, StateCode.READY])


def test_a_frame_that_is_not_modbus_is_dropped_and_the_connection_serves_on(
    modbus_link: ModbusServerLink,
) -> None:
    with socket.create_connection(("127.0.0.1", modbus_link.port), timeout=5) as s:
        s.sendall(adu(1, READ_STATE, protocol=1) + adu(2, READ_STATE))
        answer = recv_adu(s)
    assert answer[:2] == b"\x00\x02" and answer[7:] == bytes([3, 2, 0, StateCode.READY])


def test_a_length_no_modbus_frame_can_have_closes_the_connection(
    modbus_link: ModbusServerLink,
) -> None:
    with socket.create_connection(("127.0.0.1", modbus_link.port), timeout=5) as s:
        s.sendall(struct.pack(">HHHB", 1, 0, 300, 1) + READ_STATE)
        assert s.recv(16) == b""  # closed: the stream cannot be followed
    with socket.create_connection(("127.0.0.1", modbus_link.port), timeout=5) as s:
        s.sendall(adu(4, READ_STATE))
        assert recv_adu(s)[7:] == bytes([3, 2, 0, StateCode.READY])
