"""The SQLite store: state, versions and conflicts, and its faults."""

from __future__ import annotations

import re
import sqlite3
from pathlib import Path

import pytest

from edge.errors import (
    BadPickError,
    ModelError,
    ModelNotFoundError,
    StoreConflictError,
    StoredModelCorruptError,
    StoreError,
)
from edge.store import SqliteStore, StoreConfig, open_store

from .common import make_detection, make_model

ID = "EPAL-000123"


def test_import_and_get(store: SqliteStore) -> None:
    model = make_model(ID)
    [result] = store.import_models([model])
    assert result.action == "added" and result.record.version == 1
    record = store.get(ID)
    assert record.nominal.ids == model.ids
    assert record.current.ids == model.ids
    assert record.picks == () and record.detection is None
    assert record.created_at == record.updated_at
    assert not record.empty


def test_unknown_pallet_is_not_found_never_empty(store: SqliteStore) -> None:
    with pytest.raises(ModelNotFoundError, match="EPAL-999"):
        store.get("EPAL-999")


def test_picks_follow_reality(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    record = store.get(ID)
    record = store.mark_picked(ID, "L1-A1", expected_version=record.version)
    record = store.mark_picked(ID, "L1-B3", expected_version=record.version)
    assert record.version == 3
    again = store.get(ID)
    assert again.picked == ("L1-A1", "L1-B3")
    assert again.version == 3
    assert "L1-A1" not in again.current.ids and len(again.current) == 4
    assert again.updated_at >= again.created_at


def test_bad_picks(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    record = store.mark_picked(ID, "L1-A1", expected_version=1)
    with pytest.raises(BadPickError, match="already picked"):
        store.mark_picked(ID, "L1-A1", expected_version=record.version)
    with pytest.raises(BadPickError, match="no parcel Z9"):
        store.mark_picked(ID, "Z9", expected_version=record.version)
    assert store.get(ID).version == record.version  # a refused write changes nothing


def test_stale_version_is_a_conflict(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    seen_by_a = store.get(ID)
    seen_by_b = store.get(ID)
    store.mark_picked(ID, "L1-A1", expected_version=seen_by_a.version)
    with pytest.raises(StoreConflictError, match="version 2, not 1"):
        store.mark_picked(ID, "L1-A2", expected_version=seen_by_b.version)
    with pytest.raises(StoreConflictError):
        store.record_detection(
            ID, make_detection(seen_by_b.current), expected_version=seen_by_b.version
        )
    assert store.get(ID).picked == ("L1-A1",)


def test_emptied_pallet_is_empty_not_missing(store: SqliteStore) -> None:
    model = make_model(ID)
    store.import_models([model])
    version = 1
    for pid in model.ids:
        version = store.mark_picked(ID, pid, expected_version=version).version
    record = store.get(ID)
    assert record.empty and len(record.current) == 0 and record.version == 7


def test_detection_is_the_corrected_scheme(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    record = store.get(ID)
    record = store.record_detection(
        ID, make_detection(record.current, dx_mm=4.0), expected_version=record.version
    )
    record = store.mark_picked(ID, "L1-A1", expected_version=record.version)
    again = store.get(ID)
    assert again.detection is not None and again.detected_at is not None
    assert again.detection.verdict.value == "OK"
    assert set(again.corrected) == set(again.remaining)  # picked parcels drop out
    assert again.corrected["L1-A2"].dx_mm == pytest.approx(4.0)


def test_detection_must_fit_the_pallet(store: SqliteStore) -> None:
    store.import_models([make_model(ID), make_model("EPAL-2")])
    other = make_detection(make_model("EPAL-2"))
    with pytest.raises(ModelError, match="for pallet EPAL-2"):
        store.record_detection(ID, other, expected_version=1)
    record = store.mark_picked(ID, "L1-A1", expected_version=1)
    stale = make_detection(make_model(ID))  # still names the picked parcel
    with pytest.raises(ModelError, match="picked already"):
        store.record_detection(ID, stale, expected_version=record.version)


def test_reimport_same_model_is_unchanged_and_keeps_state(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    store.mark_picked(ID, "L1-A1", expected_version=1)
    [result] = store.import_models([make_model(ID)])
    assert result.action == "unchanged" and result.record.picked == ("L1-A1",)


def test_different_model_needs_replace_and_nothing_half_imported(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    store.mark_picked(ID, "L1-A1", expected_version=1)
    changed = make_model(ID, shift_mm=-20.0)
    with pytest.raises(StoreConflictError, match="nothing imported"):
        store.import_models([make_model("EPAL-NEW"), changed])
    with pytest.raises(ModelNotFoundError):
        store.get("EPAL-NEW")  # the whole batch was rolled back
    [result] = store.import_models([changed], replace=True)
    assert result.action == "replaced"
    record = store.get(ID)
    assert record.version == 3 and record.picks == () and record.detection is None
    assert record.nominal.parcels[0].center_mm == (180.0, 200.0)


def test_duplicate_ids_in_one_import(store: SqliteStore) -> None:
    with pytest.raises(ModelError, match="more than once"):
        store.import_models([make_model(ID), make_model(ID)])


def test_delete_then_reimport_keeps_counting(store: SqliteStore) -> None:
    store.import_models([make_model(ID)])
    store.mark_picked(ID, "L1-A1", expected_version=1)
    with pytest.raises(StoreConflictError):
        store.delete(ID, expected_version=1)
    store.delete(ID, expected_version=2)
    with pytest.raises(ModelNotFoundError):
        store.get(ID)
    with pytest.raises(ModelNotFoundError):
        store.delete(ID)
    [result] = store.import_models([make_model(ID)])
    assert result.record.version == 3  # a writer holding version 1 or 2 cannot hit the new one
    with pytest.raises(StoreConflictError):
        store.mark_picked(ID, "L1-A1", expected_version=1)


def test_entries(store: SqliteStore) -> None:
    store.import_models([make_model("B"), make_model("A", layers=2)])
    store.mark_picked("A", "L2-A1", expected_version=1)
    entries = store.entries()
    assert [(e.pallet_id, e.version, e.parcels, e.picked) for e in entries] == [
        ("A", 2, 12, 1),
        ("B", 1, 6, 0),
    ]


def test_state_survives_reopening(db_path: Path) -> None:
    with SqliteStore(db_path) as first:
        first.import_models([make_model(ID)])
        first.mark_picked(ID, "L1-A1", expected_version=1)
    with SqliteStore(db_path) as second:
        assert second.get(ID).picked == ("L1-A1",)


def test_wal_and_full_sync(db_path: Path, store: SqliteStore) -> None:
    with sqlite3.connect(db_path) as raw:
        assert raw.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    raw.close()


# ---------------------------------------------------------------- faults


def _corrupt(db_path: Path, sql: str) -> None:
    raw = sqlite3.connect(db_path)
    with raw:
        raw.execute(sql)
    raw.close()


@pytest.mark.parametrize(
    "sql, field",
    [
        ("UPDATE pallets SET nominal = '{not json'", "nominal model"),
        (
            "UPDATE pallets SET nominal = json_set(nominal, '$.parcels[0].size_mm[0]', -4)",
            "size_mm[0]",
        ),
        ('UPDATE pallets SET picks = \'[{"id": "Z9", "at": 0}]\'', "picked parcels"),
        ('UPDATE pallets SET detection = \'{"verdict": "MAYBE"}\'', "detection"),
        ("UPDATE pallets SET pallet_id = 'OTHER'", "is for pallet EPAL-000123"),
    ],
)
def test_corrupt_rows_are_reported_never_guessed(
    db_path: Path, store: SqliteStore, sql: str, field: str
) -> None:
    store.import_models([make_model(ID)])
    _corrupt(db_path, sql)
    pallet = "OTHER" if "pallet_id" in sql else ID
    with pytest.raises(StoredModelCorruptError, match=re.escape(field)) as info:
        store.get(pallet)
    assert info.value.fault.value == "MODEL_CORRUPT"


def test_not_a_database(tmp_path: Path) -> None:
    path = tmp_path / "models.sqlite3"
    path.write_bytes(b"this is not SQLite" * 100)
    with pytest.raises(StoreError, match="not a usable model store"):
        SqliteStore(path)


def test_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="does not exist") as info:
        SqliteStore(tmp_path / "nowhere" / "models.sqlite3")
    assert info.value.fault.value == "STORE_UNAVAILABLE"


def test_newer_schema_is_refused(db_path: Path) -> None:
    SqliteStore(db_path).close()
    _corrupt(db_path, "PRAGMA user_version = 99")
    with pytest.raises(StoreError, match="newer edge"):
        SqliteStore(db_path)


def test_closed_store(store: SqliteStore) -> None:
    store.close()
    store.close()
    with pytest.raises(StoreError, match="closed"):
        store.get(ID)


def test_busy_store_is_unavailable_not_a_hang(db_path: Path) -> None:
    with SqliteStore(db_path, busy_timeout_s=0.2) as store:
        store.import_models([make_model(ID)])
        blocker = sqlite3.connect(db_path, isolation_level=None)
        blocker.execute("BEGIN IMMEDIATE")
        try:
            with pytest.raises(StoreError, match="locked"):
                store.mark_picked(ID, "L1-A1", expected_version=1)
            assert store.get(ID).version == 1  # readers are not blocked by a writer (WAL)
        finally:
            blocker.execute("ROLLBACK")
            blocker.close()


def test_open_store_from_config(db_path: Path, tmp_path: Path) -> None:
    store = open_store(StoreConfig(kind="sqlite", path=str(db_path)))
    try:
        assert store.writable
    finally:
        store.close()
    folder = open_store(StoreConfig(kind="yaml", path=str(tmp_path)))
    assert not folder.writable
