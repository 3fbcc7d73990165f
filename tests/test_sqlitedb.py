"""The shared SQLite layer: migrations, transactions, refusals and error translation."""

from __future__ import annotations

import multiprocessing
import sqlite3
import time
from multiprocessing import Queue
from pathlib import Path

import pytest

from edge.errors import EdgeError
from edge.sqlitedb import Database, Schema, statements


class ThingError(EdgeError):
    """The owner's error class: every failure must come out as one of these."""


V1 = "CREATE TABLE things (name TEXT PRIMARY KEY, note TEXT DEFAULT 'a;b');"
V2 = """
-- a comment; with a semicolon
ALTER TABLE things ADD COLUMN size INTEGER NOT NULL DEFAULT 0;
INSERT INTO things (name, note) VALUES ('seed', 'x;y');
"""
SCHEMA_1 = Schema("thing file", migrations=(V1,), application_id=0x7468696E)
SCHEMA_2 = Schema("thing file", migrations=(V1, V2), application_id=0x7468696E)


def open_db(path: Path, schema: Schema = SCHEMA_1, **kw: object) -> Database:
    return Database(path, schema, ThingError, busy_timeout_s=0.2, **kw)  # type: ignore[arg-type]


def test_statements_split_on_complete_statements_only() -> None:
    assert statements(V1) == [V1]
    assert statements(V2) == [
        "-- a comment; with a semicolon\nALTER TABLE things ADD COLUMN size INTEGER NOT NULL "
        "DEFAULT 0;",
        "INSERT INTO things (name, note) VALUES ('seed', 'x;y');",
    ]
    assert statements("SELECT 1;\nSELECT 2") == ["SELECT 1;", "SELECT 2"]


def test_a_new_file_is_wal_full_sync_with_the_schema_and_id(tmp_path: Path) -> None:
    with_path = tmp_path / "t.sqlite"
    db = open_db(with_path)
    try:
        assert db.read("PRAGMA journal_mode") == [("wal",)]
        assert db.read("PRAGMA synchronous") == [(2,)]
        assert db.read("PRAGMA user_version") == [(1,)]
        assert db.read("PRAGMA application_id") == [(0x7468696E,)]
    finally:
        db.close()


def test_migrations_run_once_in_order_from_the_version_found(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    db = open_db(path)
    with db.transaction("add a thing") as c:
        c.execute("INSERT INTO things (name) VALUES ('old')")
    db.close()
    for _ in range(2):  # the second open finds version 2 and changes nothing
        db = open_db(path, SCHEMA_2)
        assert db.read("PRAGMA user_version") == [(2,)]
        assert db.read("SELECT name, note, size FROM things ORDER BY name") == [
            ("old", "a;b", 0),
            ("seed", "x;y", 0),
        ]
        db.close()


def test_a_failing_migration_leaves_the_file_as_it_was(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    open_db(path).close()
    broken = Schema(
        "thing file",
        migrations=(V1, "ALTER TABLE nowhere ADD COLUMN x;"),
        application_id=SCHEMA_1.application_id,
    )
    with pytest.raises(ThingError, match="cannot prepare the schema: no such table: nowhere"):
        open_db(path, broken)
    db = open_db(path)
    assert db.read("PRAGMA user_version") == [(1,)]
    db.close()


def test_an_error_inside_a_transaction_rolls_it_back_and_is_translated(tmp_path: Path) -> None:
    db = open_db(tmp_path / "t.sqlite")
    try:
        with (
            pytest.raises(ThingError, match="cannot add two things: UNIQUE constraint"),
            db.transaction("add two things") as c,
        ):
            c.execute("INSERT INTO things (name) VALUES ('a')")
            c.execute("INSERT INTO things (name) VALUES ('a')")
        with (
            pytest.raises(KeyError),
            db.transaction("add a thing") as c,
        ):  # not ours to translate: re-raised as it is
            c.execute("INSERT INTO things (name) VALUES ('b')")
            raise KeyError("b")
        with (
            pytest.raises(ThingError, match="cannot touch a file: .*gone"),
            db.transaction("touch a file"),
        ):
            raise FileNotFoundError(2, "gone")
        assert db.read("SELECT COUNT(*) FROM things") == [(0,)]
        with db.transaction("add a thing") as c:  # the connection is usable again
            c.execute("INSERT INTO things (name) VALUES ('c')")
        assert db.read("SELECT name FROM things") == [("c",)]
    finally:
        db.close()


def test_a_failed_commit_is_not_rolled_back_twice(tmp_path: Path) -> None:
    # A deferred foreign key fails at COMMIT, which SQLite then leaves open: the layer
    # must roll back exactly when SQLite says a transaction is still open.
    schema = Schema(
        "thing file",
        migrations=(
            "CREATE TABLE a (id INTEGER PRIMARY KEY);"
            "CREATE TABLE b (a_id INTEGER REFERENCES a (id) DEFERRABLE INITIALLY DEFERRED);",
        ),
    )
    db = Database(tmp_path / "fk.sqlite", schema, ThingError)
    try:
        db.read("PRAGMA foreign_keys = ON")
        with (
            pytest.raises(ThingError, match="cannot link: FOREIGN KEY constraint failed"),
            db.transaction("link") as c,
        ):
            c.execute("INSERT INTO b VALUES (7)")
        assert db.read("SELECT COUNT(*) FROM b") == [(0,)]
        with db.transaction("link") as c:
            c.execute("INSERT INTO a VALUES (7)")
            c.execute("INSERT INTO b VALUES (7)")
    finally:
        db.close()


def test_a_busy_writer_lock_is_an_error_not_a_hang(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    db = open_db(path)
    blocker = sqlite3.connect(path, isolation_level=None)
    blocker.execute("BEGIN IMMEDIATE")
    try:
        with (
            pytest.raises(ThingError, match="cannot add a thing: database is locked"),
            db.transaction("add a thing"),
        ):
            pass
        assert db.read("SELECT COUNT(*) FROM things") == [(0,)]  # readers do not wait (WAL)
    finally:
        blocker.execute("ROLLBACK")
        blocker.close()
        db.close()


@pytest.mark.parametrize(
    ("prepare", "message"),
    [
        (
            lambda p: p.write_bytes(b"not SQLite at all" * 64),
            "not a usable thing file: file is not a database",
        ),
        (
            lambda p: _sql(p, "CREATE TABLE other (x)"),
            "not a thing file \\(SQLite application id 0x0, a thing file has 0x7468696e\\)",
        ),
        (
            lambda p: _sql(p, "PRAGMA application_id = 5"),
            "not a thing file \\(SQLite application id 0x5",
        ),
        (
            lambda p: (open_db(p).close(), _sql(p, "PRAGMA user_version = 9")),
            "written by a newer edge \\(thing file schema 9, this one knows 1\\)",
        ),
    ],
)
def test_files_that_are_not_ours_are_refused_naming_the_file(
    tmp_path: Path,
    prepare,
    message: str,  # type: ignore[no-untyped-def]
) -> None:
    path = tmp_path / "t.sqlite"
    prepare(path)
    before = path.read_bytes()
    for read_only in (False, True):
        with pytest.raises(ThingError, match=f"{path}: {message}"):
            open_db(path, read_only=read_only)
    assert path.read_bytes() == before


def test_missing_files_and_folders(tmp_path: Path) -> None:
    with pytest.raises(ThingError, match="folder .*nowhere does not exist"):
        open_db(tmp_path / "nowhere" / "t.sqlite")
    for kw in ({"read_only": True}, {"create": False}):
        with pytest.raises(ThingError, match=f"{tmp_path / 't.sqlite'}: no thing file here"):
            open_db(tmp_path / "t.sqlite", **kw)
        assert list(tmp_path.iterdir()) == []  # nothing left behind
    (tmp_path / "empty.sqlite").touch()
    with pytest.raises(ThingError, match="an empty file, not a thing file"):
        open_db(tmp_path / "empty.sqlite", read_only=True)


def test_read_only_refuses_writes_and_closed_refuses_everything(tmp_path: Path) -> None:
    path = tmp_path / "t.sqlite"
    open_db(path).close()
    reader = open_db(path, read_only=True)
    with (
        pytest.raises(ThingError, match="cannot add a thing: opened read-only"),
        reader.transaction("add a thing"),
    ):
        pass
    with pytest.raises(ThingError, match="attempt to write a readonly database"):
        reader.read("INSERT INTO things (name) VALUES ('x')")
    reader.close()
    reader.close()
    assert reader.closed
    with pytest.raises(ThingError, match="the thing file is closed"):
        reader.read("SELECT 1")


def _sql(path: Path, sql: str) -> None:
    raw = sqlite3.connect(path)
    raw.execute(sql)
    raw.commit()
    raw.close()


def test_without_an_application_id_other_tables_still_tell_a_foreign_file(tmp_path: Path) -> None:
    plain = Schema("thing file", migrations=(V1,))  # as the model store: no application id
    path = tmp_path / "t.sqlite"
    _sql(path, "CREATE TABLE other (x)")
    with pytest.raises(ThingError, match="not a thing file \\(an SQLite file with other tables\\)"):
        Database(path, plain, ThingError)
    db = Database(tmp_path / "new.sqlite", plain, ThingError)
    assert db.read("PRAGMA application_id") == [(0,)] and db.read("PRAGMA user_version") == [(1,)]
    db.close()


def _open_at(path: Path, start: float, results: Queue) -> None:  # type: ignore[type-arg]
    """A process that opens ``path`` at ``start`` (as the cell and its listener do)."""
    while time.time() < start:
        pass
    try:
        Database(path, SCHEMA_2, ThingError, busy_timeout_s=5.0).close()
        results.put("ok")
    except Exception as err:  # noqa: BLE001 - every failure goes back to the test
        results.put(repr(err))


def test_processes_creating_one_new_file_at_once_all_open_it(tmp_path: Path) -> None:
    """Four processes opening a new file at the same moment, 20 times: each open succeeds.

    Before, about one open in ten failed: a reader saw the tables of a file another process
    had just created without yet its id, or switching to WAL met the other's switch.
    """
    context = multiprocessing.get_context("fork")
    failures = []
    for round_ in range(20):
        path = tmp_path / f"{round_}.sqlite3"
        results = context.Queue()
        start = time.time() + 0.05
        openers = [context.Process(target=_open_at, args=(path, start, results)) for _ in range(4)]
        for p in openers:
            p.start()
        failures += [r for r in (results.get(timeout=30) for _ in openers) if r != "ok"]
        for p in openers:
            p.join(30)
        db = open_db(path, SCHEMA_2)
        assert db.found_version() == 2
        db.close()
    assert not failures, failures[:3]
