"""SQLite as the model store and the cycle journal use it: one way to open, write, migrate, fail.

- :class:`Database` opens one connection to a file. For writing it is in WAL
  mode with ``synchronous=FULL`` (a commit is on disk before it returns) and
  its schema is brought up to date; read-only (``mode=ro``) it is checked,
  never changed. ``create=False`` refuses a missing file instead of leaving a
  new empty one behind.
- :meth:`Database.transaction` is one ``BEGIN IMMEDIATE … COMMIT``: it holds
  SQLite's write lock from its start, so a read-check-write inside it cannot
  race another writer. On any error it rolls back (when SQLite has not
  already) and re-raises.
- A :class:`Schema` is numbered migrations (``PRAGMA user_version``) and an
  optional ``PRAGMA application_id`` that tells our files from other SQLite
  files. A file from a newer edge, a foreign file or a damaged one is refused.
- Every ``sqlite3.Error`` (and an ``OSError`` inside a transaction) becomes
  the owner's error class (``StoreError``, ``JournalError``) with
  ``raise … from err``, naming the file and what was being done.

Only the adapters that own a file (``edge.store.sqlite``, ``edge.journal``)
use this module; it knows nothing of models or cycles.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import quote

from edge.errors import EdgeError

# How long a file's opener waits before it asks again to switch the file to WAL.
WAL_RETRY_S = 0.01

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Schema:
    """What a file of one kind holds, version by version.

    ``migrations[k]`` is the SQL script that takes a file from schema version
    ``k`` to ``k + 1`` (version 0: an empty file); ``application_id``, when
    not 0, is written into a new file and required of an existing one.
    """

    kind: str  # "model store", "cycle journal": how errors name the file
    migrations: tuple[str, ...]
    application_id: int = 0

    @property
    def version(self) -> int:
        return len(self.migrations)


def statements(script: str) -> list[str]:
    """The complete SQL statements of a script, in order (``;`` in strings and comments kept)."""
    out: list[str] = []
    start = 0
    for end, char in enumerate(script):
        if char == ";" and sqlite3.complete_statement(script[start : end + 1]):
            out.append(script[start : end + 1].strip())
            start = end + 1
    rest = script[start:].strip()
    if rest and not all(line.strip().startswith("--") for line in rest.splitlines()):
        out.append(rest)  # a last statement without its ';'
    return out


class Database:
    """One SQLite connection of an owner (the store, the journal), safe to share across threads.

    Parameters
    ----------
    path
        The file; its folder must exist.
    schema
        What the file must hold.
    error
        The owner's error class; every failure is raised as one of these.
    busy_timeout_s
        How long a statement waits for another connection's lock.
    read_only
        Open an existing file for reading only: no WAL switch, no migration.
    create
        Whether a missing file may be created (writing only).
    """

    def __init__(
        self,
        path: str | Path,
        schema: Schema,
        error: type[EdgeError],
        *,
        busy_timeout_s: float = 5.0,
        read_only: bool = False,
        create: bool = True,
    ) -> None:
        self.path = Path(path)
        self.schema = schema
        self.error = error
        self.read_only = read_only
        self.busy_timeout_s = busy_timeout_s
        self._lock = threading.RLock()
        self._conn: sqlite3.Connection | None = None
        kind = schema.kind
        if not self.path.parent.is_dir():
            raise error(
                f"{self.path}: cannot open the {kind}: folder {self.path.parent} does not exist"
            )
        if (read_only or not create) and not self.path.is_file():
            raise error(f"{self.path}: no {kind} here")
        mode = "ro" if read_only else ("rwc" if create else "rw")
        try:
            self._conn = sqlite3.connect(
                f"file:{quote(str(self.path))}?mode={mode}",
                uri=True,
                timeout=busy_timeout_s,
                isolation_level=None,  # we say BEGIN and COMMIT ourselves
                check_same_thread=False,  # guarded by self._lock
            )
        except sqlite3.Error as err:
            raise error(f"{self.path}: cannot open the {kind}: {err}") from err
        try:
            self.found_version()  # before anything is written: a foreign file stays as it was
            if not read_only:
                self._use_wal()
                self._migrate()
        except sqlite3.Error as err:
            self.close()
            raise error(f"{self.path}: not a usable {kind}: {err}") from err
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------- schema

    def found_version(self) -> int:
        """The file's schema version (0: a new, empty file); refuses foreign and newer files."""
        kind, want = self.schema.kind, self.schema.application_id
        # One statement, one snapshot: read one by one, a file another process is creating
        # could show its tables without yet its id.
        version, app, tables = (
            self._db()
            .execute(
                "SELECT (SELECT user_version FROM pragma_user_version),"
                " (SELECT application_id FROM pragma_application_id),"
                " (SELECT COUNT(*) FROM sqlite_schema)"
            )
            .fetchone()
        )
        if (version, app, tables) == (0, 0, 0):
            if self.read_only:
                raise self.error(f"{self.path}: an empty file, not a {kind}")
            return 0
        if app != want:
            raise self.error(
                f"{self.path}: not a {kind} "
                f"(SQLite application id {app:#x}, a {kind} has {want:#x})"
            )
        if version == 0:
            raise self.error(f"{self.path}: not a {kind} (an SQLite file with other tables)")
        if version > self.schema.version:
            raise self.error(
                f"{self.path}: written by a newer edge ({kind} schema {version}, this one "
                f"knows {self.schema.version}); open it with that version"
            )
        return int(version)

    def _use_wal(self) -> None:
        # Two processes switching a new file to WAL at once: SQLite answers one "database is
        # locked" at once, without waiting the busy timeout (it would deadlock): try again.
        deadline = time.monotonic() + self.busy_timeout_s
        while True:
            try:
                mode = self._db().execute("PRAGMA journal_mode=WAL").fetchone()[0]
                break
            except sqlite3.OperationalError as err:
                if "locked" not in str(err) or time.monotonic() >= deadline:
                    raise
                time.sleep(WAL_RETRY_S)
        if str(mode).lower() != "wal":
            raise self.error(
                f"{self.path}: the file system does not allow WAL mode "
                f"(journal mode stays {mode}); use a local disk"
            )
        self._db().execute("PRAGMA synchronous=FULL")

    def _migrate(self) -> None:
        kind = self.schema.kind
        with self.transaction("prepare the schema") as db:
            found = self.found_version()
            for version in range(found, self.schema.version):
                for statement in statements(self.schema.migrations[version]):
                    db.execute(statement)
                logger.info("%s: %s schema %d -> %d", self.path, kind, version, version + 1)
            if found == 0 and self.schema.application_id:
                db.execute(f"PRAGMA application_id = {int(self.schema.application_id)}")
            if found < self.schema.version:
                db.execute(f"PRAGMA user_version = {self.schema.version}")

    # ------------------------------------------------------------- use

    def _db(self) -> sqlite3.Connection:
        if self._conn is None:
            raise self.error(f"{self.path}: the {self.schema.kind} is closed")
        return self._conn

    @contextmanager
    def transaction(self, doing: str) -> Iterator[sqlite3.Connection]:
        """One write transaction, holding SQLite's write lock from its start.

        ``doing`` completes "cannot …" in the error (``"record a pick"``).
        """
        with self._lock:
            db = self._db()
            if self.read_only:
                raise self.error(f"{self.path}: cannot {doing}: opened read-only")
            try:
                db.execute("BEGIN IMMEDIATE")
            except sqlite3.Error as err:
                raise self.error(f"{self.path}: cannot {doing}: {err}") from err
            try:
                yield db
                db.execute("COMMIT")
            except BaseException as err:
                if db.in_transaction:  # a failed COMMIT may have rolled back already
                    try:
                        db.execute("ROLLBACK")
                    except sqlite3.Error:
                        logger.exception("%s: rollback failed", self.path)
                if isinstance(err, sqlite3.Error | OSError):
                    raise self.error(f"{self.path}: cannot {doing}: {err}") from err
                raise

    def read(self, sql: str, args: Sequence[Any] = ()) -> list[Any]:
        """Every row of one query, outside any write transaction of this connection."""
        with self._lock:
            try:
                return self._db().execute(sql, args).fetchall()
            except sqlite3.Error as err:
                raise self.error(f"{self.path}: cannot read the {self.schema.kind}: {err}") from err

    @property
    def closed(self) -> bool:
        return self._conn is None

    def close(self) -> None:
        """Release the file (idempotent)."""
        with self._lock:
            conn, self._conn = self._conn, None
        if conn is not None:
            conn.close()
