"""Package data and provenance: what a wheel carries, how a map is named, which edge ran a cycle."""

from __future__ import annotations

import json
import re
import shutil
import sqlite3
import subprocess
import tomllib
from datetime import UTC, datetime
from pathlib import Path

import pytest

from edge import __version__, packaged
from edge.build_info import BuildInfo, build_info, git_revision, parse_build_file
from edge.cellconfig import load_cell_config, parse_cell_config
from edge.cli import main
from edge.errors import ConfigError
from edge.journal import CycleRecord, Journal, JournalConfig
from edge.journal.schema import SCHEMA

REPO = Path(__file__).resolve().parents[2]
PYPROJECT = tomllib.loads((REPO / "pyproject.toml").read_text())
SETUPTOOLS = PYPROJECT["tool"]["setuptools"]


# ----------------------------------------------------------------- what the wheel carries


def test_data_folders_are_mapped_into_the_package() -> None:
    # plc_maps/ and configs/ stay the only copy; the package names them.
    assert SETUPTOOLS["package-dir"] == {"edge.plc_maps": "plc_maps", "edge.configs": "configs"}
    assert packaged.plc_map_names() == tuple(
        sorted(p.stem for p in (REPO / "plc_maps").glob("*.yaml"))
    )
    assert packaged.config_names() == tuple(
        sorted(p.name for p in (REPO / "configs").glob("*.yaml"))
    )
    for name in packaged.plc_map_names():
        shipped = packaged.plc_map_path(name)
        assert shipped.read_bytes() == (REPO / "plc_maps" / f"{name}.yaml").read_bytes()
    for name in (packaged.DEMO_CONFIG, packaged.CELL_TEMPLATE):
        shipped = packaged.config_path(name)
        assert shipped.read_bytes() == (REPO / "configs" / name).read_bytes()


# ----------------------------------------------------------------- naming a register map


def plc(section: dict[str, object]) -> object:
    return parse_cell_config({"plc": section}, "cell.yaml").plc


def test_a_map_is_named_by_its_packaged_name_or_by_a_file(tmp_path: Path) -> None:
    assert plc({}).map_path == packaged.plc_map_path("modbus")  # type: ignore[attr-defined]
    s7 = plc({"protocol": "s7", "s7_host": "127.0.0.1"})
    assert s7.map_path == packaged.plc_map_path("s7")  # type: ignore[attr-defined]
    assert s7.map_path.name == "s7.yaml"  # type: ignore[attr-defined]
    own = tmp_path / "my-map.yaml"
    assert plc({"map": str(own)}).map_path == own  # type: ignore[attr-defined]
    assert plc({"map": "maps/cell7.yml"}).map_path == Path("maps/cell7.yml")  # type: ignore[attr-defined]


@pytest.mark.parametrize("value", ["modbs", "my-map", "S7"])
def test_an_unknown_map_name_is_an_error_naming_key_and_choices(value: str) -> None:
    with pytest.raises(ConfigError) as err:
        plc({"map": value})
    message = str(err.value)
    assert message.startswith("cell.yaml: plc: map: no packaged register map")
    assert repr(value) in message and "modbus, s7" in message and ".yaml" in message


def test_plc_map_command_takes_a_packaged_name(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["plc-map", "s7", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["protocol"] == "s7"
    assert main(["plc-map", "nosuch"]) == 2
    assert "no packaged register map 'nosuch'" in capsys.readouterr().err


def test_warm_up_command_loads_the_kernels_the_configuration_needs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # What the package's postinst runs: it reports what numba did, exit 0 when in use.
    cell = tmp_path / "cell.yaml"
    cell.write_text(f"state_dir: {tmp_path}\n")
    assert main(["warm-up", "--config", str(cell), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["needed"] and report["in_use"] and report["why_not"] is None, report
    assert report["from_cache"] + report["compiled"] >= 6 and Path(report["cache"]).is_dir()
    cell.write_text(f"state_dir: {tmp_path}\ndetection:\n  method: paper\n")
    assert main(["warm-up", "--config", str(cell)]) == 0
    assert capsys.readouterr().out == "detection kernels: none needed (detection.method: paper)\n"
    cell.write_text(f"state_dir: {tmp_path}\nlogging:\n  level: LOUD\n")
    assert main(["warm-up", "--config", str(cell)]) == 2  # postinst says so and goes on
    assert "logging.level" in capsys.readouterr().err


def test_the_demo_is_the_packaged_demo_configuration() -> None:
    demo = load_cell_config(packaged.config_path(packaged.DEMO_CONFIG))
    assert demo.demo.enabled and demo.plc.map_path == packaged.plc_map_path("modbus")


# ----------------------------------------------------------------- version and provenance


def test_build_file_round_trips_and_a_damaged_one_is_unknown() -> None:
    info = BuildInfo(__version__, "977ea9e11848ddaf68e02ed91121b3181609dcf5", True)
    assert parse_build_file(info.to_json()) == info
    assert str(info) == f"{__version__} (git 977ea9e11848, modified)"
    assert str(BuildInfo(__version__, "ab" * 20)) == f"{__version__} (git {'ab' * 6})"
    for damaged in ("", "{", '{"revision": 1}', "[]"):
        assert parse_build_file(damaged) == BuildInfo(__version__)
    assert str(BuildInfo(__version__)) == f"{__version__} (git revision unknown)"


def test_a_checkout_reports_its_head(tmp_path: Path) -> None:
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(
        ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True, check=True
    ).stdout.strip()
    found = git_revision(REPO)
    assert found is not None and found[0] == head
    # A folder inside the checkout is not the top of a work tree: no revision from it.
    assert git_revision(REPO / "edge") is None
    assert git_revision(tmp_path) is None
    # This test runs from the checkout (the wheel and the .deb are tested in test_wheel/test_deb).
    assert build_info().revision == head


def test_version_option_prints_version_and_revision(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    out = capsys.readouterr().out.strip()
    assert out == f"edge {build_info()}"
    assert re.fullmatch(rf"edge {re.escape(__version__)} \(git [0-9a-f]{{12}}(, modified)?\)", out)


def record(k: int) -> CycleRecord:
    return CycleRecord(
        started_utc=datetime(2026, 12, 17, 8, 0, k, tzinfo=UTC),
        pallet_id=f"P{k}",
        job_id=k,
        trigger="plc",
        verdict="OK",
        code=1,
        settings_version="3f2a9c01d2e4",
    )


def test_every_journalled_cycle_records_the_edge_that_ran_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with Journal(JournalConfig(), tmp_path) as journal:
        number = journal.record(record(1))
        entry = journal.get(number)
    assert entry.edge_version == str(build_info())
    assert entry.record.settings_version == "3f2a9c01d2e4"
    path = str(tmp_path / JournalConfig().path)
    with Journal.open_read_only(path) as journal:
        assert journal.get(number).edge_version == str(build_info())
    assert main(["cycles", "show", str(number), "--journal", path, "--json"]) == 0
    shown = json.loads(capsys.readouterr().out)
    assert (shown["settings_version"], shown["edge_version"]) == ("3f2a9c01d2e4", str(build_info()))
    assert main(["cycles", "show", str(number), "--journal", path]) == 0
    assert f"  edge        {build_info()}\n" in capsys.readouterr().out


def test_a_journal_of_schema_2_is_read_as_it_is_and_migrated_by_the_writer(
    tmp_path: Path,
) -> None:
    path = tmp_path / JournalConfig().path
    with Journal(JournalConfig(), tmp_path) as journal:
        journal.record(record(1))
    # Make it the file an edge before the version column (schema 3) wrote.
    raw = sqlite3.connect(path)
    raw.execute("ALTER TABLE cycles DROP COLUMN edge_version")
    raw.execute("PRAGMA user_version = 2")
    raw.commit()
    raw.close()
    with Journal.open_read_only(path) as old:  # edge cycles on an old file: no migration
        assert old.get(1).edge_version == "" and old.get(1).record.pallet_id == "P1"
    assert sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0] == 2
    with Journal(JournalConfig(), tmp_path) as journal:  # the service: migrates, keeps cycles
        journal.record(record(2))
        assert [journal.get(n).edge_version for n in (1, 2)] == ["", str(build_info())]
        assert journal.get(1).record.pallet_id == "P1"
    assert sqlite3.connect(path).execute("PRAGMA user_version").fetchone()[0] == SCHEMA.version
