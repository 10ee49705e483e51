"""The study database: one SQLite file (WAL mode), participants and their logged events.

Stored: random participant IDs, the recruitment platform's IDs when the study link carries
them (``recruitment.py``), the condition or group assigned, statuses, timestamps (the server's,
and what the browser said of its own clock) and the answers given: no names, no addresses, no
browser details. Every event (an OpenLock action, a
trust rating, an answer) is one row written in its own committed transaction before the server
answers, so an acknowledged event survives a killed server; the state of a participant is
rebuilt from these rows.

The layout carries a version (table ``schema_version``). A database of an older version is
migrated in place (``MIGRATIONS``); one written by a newer, unknown version is refused. A new
database is created at version 1 and migrated like an old one, so every database has come the
same way. Version 2 adds to each participant their status and its reason (``status.py``), the
pilot tag, the recruitment platform's IDs and the key a returning participant is found by, and
when they were last seen; and to each event what the browser said of it (its clock).
"""

from __future__ import annotations

import asyncio
import json
import sqlite3
import threading
import time
from datetime import datetime
from pathlib import Path

SCHEMA_VERSION = 2
FILENAME = "studies.sqlite"

SCHEMA = """
CREATE TABLE schema_version (version INTEGER NOT NULL);
CREATE TABLE participants (
    id TEXT PRIMARY KEY,
    study TEXT NOT NULL,
    condition TEXT NOT NULL,
    plan TEXT NOT NULL,
    created TEXT NOT NULL
);
CREATE TABLE events (
    participant TEXT NOT NULL REFERENCES participants(id),
    seq INTEGER NOT NULL,
    kind TEXT NOT NULL,
    payload TEXT NOT NULL,
    time TEXT NOT NULL,
    PRIMARY KEY (participant, seq)
);
CREATE INDEX participants_by_study ON participants(study, condition);
"""

# version -> the SQL that takes a database of that version to the next one
MIGRATIONS: dict[int, str] = {
    1: """
ALTER TABLE participants ADD COLUMN status TEXT NOT NULL DEFAULT 'active';
ALTER TABLE participants ADD COLUMN reason TEXT NOT NULL DEFAULT '';
ALTER TABLE participants ADD COLUMN pilot INTEGER NOT NULL DEFAULT 0;
ALTER TABLE participants ADD COLUMN platform TEXT NOT NULL DEFAULT '{}';
ALTER TABLE participants ADD COLUMN platform_key TEXT;
ALTER TABLE participants ADD COLUMN last_seen TEXT;
UPDATE participants SET last_seen = COALESCE(
    (SELECT MAX(e.time) FROM events e WHERE e.participant = participants.id), created);
CREATE UNIQUE INDEX participants_by_platform ON participants(study, platform_key)
    WHERE platform_key IS NOT NULL;
ALTER TABLE events ADD COLUMN client TEXT NOT NULL DEFAULT '{}'
""",
}
PARTICIPANT_COLUMNS = (
    "id, condition, plan, created, status, reason, pilot, platform, platform_key, last_seen"
)


class SchemaError(RuntimeError):
    """The database file cannot be used: written by a schema version this howwhy cannot read,
    not a howwhy study database, damaged, or not readable and writable here."""


class DamagedLog(RuntimeError):
    """A participant's logged events do not replay (a seq gap, an impossible value, a payload
    that is not JSON): that participant is ``damaged``, everyone else is served as before."""


DEFAULT_BUSY_TIMEOUT = 10.0  # seconds a write waits for another process's lock (then 503)


def utc_now() -> str:
    """ISO-8601 UTC with milliseconds: the one timestamp format of the database."""
    return utc_stamp(time.time())


def utc_stamp(seconds: float) -> str:
    """``seconds`` since the epoch in the database's timestamp format (strings compare as
    times do)."""
    whole = time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(seconds))
    return whole + f".{int(seconds % 1 * 1000):03d}Z"


def seconds_between(later: str, earlier: str) -> float:
    """Seconds from one database timestamp to another (ValueError for one that is not)."""

    def parse(stamp: str) -> datetime:
        return datetime.fromisoformat(stamp.replace("Z", "+00:00"))

    return (parse(later) - parse(earlier)).total_seconds()


class Database:
    """The study database in ``folder/studies.sqlite``; one connection, one writer at a time.

    The write lock serialises whole read-check-write sequences (a participant's next ``seq``
    is read, checked and written under it), so two requests can never both take the same
    place; reads have a lock of their own, so a write waiting for another process's SQLite lock
    (up to ``busy_timeout`` seconds) never holds up a read. Every lock is released on every
    path, errors included (``_Transaction``, ``_Snapshot``).

    Opening checks the file (``PRAGMA quick_check``) and its schema version: a file that is not
    a howwhy database, is damaged, truncated, of a newer version, or not writable here raises
    ``SchemaError`` with one line naming the file.
    """

    def __init__(self, folder: str | Path, busy_timeout: float = DEFAULT_BUSY_TIMEOUT):
        self.folder = Path(folder)
        self.path = self.folder / FILENAME
        self.busy_timeout = busy_timeout
        self.lock = threading.RLock()
        self.read_lock = threading.RLock()
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise SchemaError(
                f"{self.folder}: cannot create the folder ({error.strerror})"
            ) from None
        self._connection = self._reader = None
        try:
            self._connection = self._connect()
            self._prepare()
            # reads go through a connection of their own: they see committed rows only, never
            # a batch the writer has begun
            self._reader = self._connect()
        except sqlite3.Error as error:
            self.close()
            raise SchemaError(f"{self.path}: {_problem(error)}") from None
        except SchemaError:
            self.close()
            raise

    def _connect(self) -> sqlite3.Connection:
        connection = sqlite3.connect(
            self.path, isolation_level=None, check_same_thread=False, timeout=self.busy_timeout
        )
        connection.execute("PRAGMA journal_mode=WAL")
        # FULL: a commit reaches the disk before the server answers (WAL's NORMAL would only
        # survive a killed process, not a power cut); `GroupCommit` shares one sync per batch
        connection.execute("PRAGMA synchronous=FULL")
        connection.execute("PRAGMA foreign_keys=ON")
        connection.execute(f"PRAGMA busy_timeout={int(self.busy_timeout * 1000)}")
        return connection

    def _prepare(self) -> None:
        (check,) = self._connection.execute("PRAGMA quick_check(1)").fetchone()
        if check != "ok":
            raise SchemaError(f"{self.path}: the database is damaged ({check})")
        tables = {
            row[0]
            for row in self._connection.execute("SELECT name FROM sqlite_master WHERE type='table'")
        }
        if not tables:  # created at version 1, then migrated as every older database is
            with self.transaction() as db:
                db.executescript_in_transaction(SCHEMA)
                db.execute("INSERT INTO schema_version VALUES (1)")
            tables = {"schema_version"}
        if "schema_version" not in tables:
            raise SchemaError(
                f"{self.path}: not a howwhy study database (no schema_version table; "
                f"tables {sorted(tables)}); give --data a folder of its own"
            )
        rows = self._connection.execute("SELECT version FROM schema_version").fetchall()
        if len(rows) != 1 or type(rows[0][0]) is not int:
            raise SchemaError(
                f"{self.path}: table schema_version should hold one whole number, holds "
                f"{[row[0] for row in rows]!r} (the database was edited?)"
            )
        (version,) = rows[0]
        if version > SCHEMA_VERSION:
            raise SchemaError(
                f"{self.path} was written by database schema version {version}; this howwhy "
                f"reads versions up to {SCHEMA_VERSION}: upgrade howwhy, or use another --data"
            )
        while version < SCHEMA_VERSION:
            if version not in MIGRATIONS:
                raise SchemaError(
                    f"{self.path}: schema version {version} has no migration to {SCHEMA_VERSION}"
                )
            with self.transaction() as db:
                db.executescript_in_transaction(MIGRATIONS[version])
                version += 1
                db.execute("UPDATE schema_version SET version = ?", (version,))

    def executescript_in_transaction(self, script: str) -> None:
        for statement in script.split(";"):
            if statement.strip():
                self._connection.execute(statement)

    def execute(self, sql: str, parameters=()) -> sqlite3.Cursor:
        """A statement on the writing connection (inside ``transaction`` for writes)."""
        return self._connection.execute(sql, parameters)

    def read(self, sql: str, parameters=()) -> list[tuple]:
        """The rows of a query, as committed."""
        with self.read_lock:
            return self._reader.execute(sql, parameters).fetchall()

    def snapshot(self):
        """``with db.snapshot():`` the reads inside see one committed state of the database."""
        return _Snapshot(self)

    def write_batch(self, items: list[list[tuple[str, tuple]]]) -> list[Exception | None]:
        """Commit several writes in one transaction, each item (a list of statements) in a
        savepoint of its own so that one failing item leaves the others in; the error of
        each item, or None."""
        outcomes: list[Exception | None] = []
        with self.transaction():
            for item in items:
                self._connection.execute("SAVEPOINT item")
                try:
                    for sql, parameters in item:
                        self._connection.execute(sql, parameters)
                except sqlite3.Error as error:
                    if not self._connection.in_transaction:
                        # SQLite rolled the whole transaction back (a full disk does): every
                        # item of the batch failed
                        raise
                    self._connection.execute("ROLLBACK TO item")
                    outcomes.append(error)
                else:
                    outcomes.append(None)
                self._connection.execute("RELEASE item")
        return outcomes

    def transaction(self):
        """``with db.transaction():`` one committed transaction (rolled back on an error)."""
        return _Transaction(self)

    def close(self) -> None:
        with self.lock, self.read_lock:
            for connection in (self._connection, self._reader):
                if connection is not None:
                    connection.close()

    # ---- participants and events

    @staticmethod
    def participant_row(
        participant: str,
        study: str,
        condition: str,
        plan: dict,
        *,
        status: str = "active",
        pilot: bool = False,
        platform: dict | None = None,
        platform_key: str | None = None,
    ):
        """The statement that records a new participant."""
        now = utc_now()
        values = (
            participant, study, condition, json.dumps(plan), now, status, "", int(pilot),
            json.dumps(platform or {}), platform_key, now,
        )  # fmt: skip
        columns = "id, study, " + PARTICIPANT_COLUMNS.removeprefix("id, ")
        return f"INSERT INTO participants ({columns}) VALUES ({', '.join('?' * 11)})", values

    @staticmethod
    def event_rows(
        participant: str, seq: int, kind: str, payload: dict, stamp: str, client: dict | None = None
    ) -> list[tuple[str, tuple]]:
        """The statements that record event ``seq`` of a participant: the event, and the
        participant seen now (a participant marked abandoned who comes back is active again)."""
        event = (participant, seq, kind, json.dumps(payload), stamp, json.dumps(client or {}))
        return [
            ("INSERT INTO events VALUES (?, ?, ?, ?, ?, ?)", event),
            (
                "UPDATE participants SET last_seen = ?, status = CASE status "
                "WHEN 'abandoned' THEN 'active' ELSE status END WHERE id = ?",
                (stamp, participant),
            ),
        ]

    @staticmethod
    def status_row(participant: str, status: str, reason: str = ""):
        """The statement that sets a participant's stored status (``status.STORED``)."""
        return (
            "UPDATE participants SET status = ?, reason = ? WHERE id = ?",
            (status, reason, participant),
        )

    def participant(self, participant: str, study: str) -> dict | None:
        rows = self.read(
            f"SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE id = ? AND study = ?",
            (participant, study),
        )
        return _participant_record(*rows[0]) if rows else None

    def participant_by_platform(self, study: str, key: str) -> dict | None:
        """The participant a recruitment platform's IDs name (``recruitment.Recruitment.key``)."""
        rows = self.read(
            f"SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study = ? AND platform_key = ?",
            (study, key),
        )
        return _participant_record(*rows[0]) if rows else None

    def participants(self, study: str) -> list[dict]:
        """Every participant of ``study``; one whose plan does not decode carries
        ``"damaged"``: the reason (its plan is then None)."""
        rows = self.read(
            f"SELECT {PARTICIPANT_COLUMNS} FROM participants WHERE study = ? ORDER BY created, id",
            (study,),
        )
        return [_participant_record(*row) for row in rows]

    def study_of(self, participant: str) -> str | None:
        rows = self.read("SELECT study FROM participants WHERE id = ?", (participant,))
        return rows[0][0] if rows else None

    def condition_counts(self, study: str) -> dict[str, int]:
        rows = self.read(
            "SELECT condition, COUNT(*) FROM participants WHERE study = ? GROUP BY condition",
            (study,),
        )
        return dict(rows)

    def events(self, participant: str) -> list[dict]:
        """The participant's logged events in order; DamagedLog when one does not decode or
        the seqs are not 0, 1, 2, ..."""
        rows = self.read(
            "SELECT seq, kind, payload, time, client FROM events WHERE participant = ? "
            "ORDER BY seq",
            (participant,),
        )
        out = []
        for expected, (seq, kind, payload, stamp, client) in enumerate(rows):
            if seq != expected:
                raise DamagedLog(f"event seq {seq} where {expected} was expected (a gap)")
            try:
                decoded = json.loads(payload)
            except (TypeError, ValueError):
                raise DamagedLog(f"event {seq} ({kind}): its payload is not JSON") from None
            if not isinstance(decoded, dict):
                raise DamagedLog(f"event {seq} ({kind}): its payload is not a JSON object")
            try:
                client = json.loads(client)
            except (TypeError, ValueError):
                client = {}  # what the browser said is a note, never needed to replay
            out.append(
                {"seq": seq, "kind": kind, "payload": decoded, "time": stamp, "client": client}
            )
        return out


def _participant_record(
    participant, condition, plan, created, status, reason, pilot, platform, platform_key, seen
) -> dict:
    try:
        platform = json.loads(platform)
    except (TypeError, ValueError):
        platform = {}
    record = {
        "id": participant,
        "condition": condition,
        "plan": None,
        "created": created,
        "status": status,
        "reason": reason,
        "pilot": bool(pilot),
        "platform": platform if isinstance(platform, dict) else {},
        "platform_key": platform_key,
        "last_seen": seen,
    }
    try:
        record["plan"] = json.loads(plan)
    except (TypeError, ValueError):
        record["damaged"] = "the participant's plan is not JSON"
    else:
        if not isinstance(record["plan"], dict):
            record["plan"] = None
            record["damaged"] = "the participant's plan is not a JSON object"
    return record


def _problem(error: sqlite3.Error) -> str:
    """One line for an SQLite error at open: what it means for the user."""
    text = str(error)
    if isinstance(error, sqlite3.DatabaseError) and (
        "not a database" in text or "malformed" in text
    ):
        return f"not a readable SQLite study database ({text}); restore it from a backup"
    if "readonly" in text or "unable to open" in text:
        return f"cannot be opened for writing ({text}); check the folder's permissions"
    return text


class _Snapshot:
    def __init__(self, database: Database):
        self.database = database

    def __enter__(self) -> Database:
        self.database.read_lock.acquire()
        try:
            self.database._reader.execute("BEGIN")
        except BaseException:
            self.database.read_lock.release()
            raise
        return self.database

    def __exit__(self, kind, error, traceback) -> None:
        try:
            self.database._reader.execute("COMMIT")
        finally:
            self.database.read_lock.release()


class _Transaction:
    def __init__(self, database: Database):
        self.database = database

    def __enter__(self) -> Database:
        self.database.lock.acquire()
        try:  # BEGIN IMMEDIATE raises "database is locked" after the busy timeout
            self.database.execute("BEGIN IMMEDIATE")
        except BaseException:
            self.database.lock.release()
            raise
        return self.database

    def __exit__(self, kind, error, traceback) -> None:
        try:
            if kind is None:
                self.database.execute("COMMIT")
            elif self.database._connection.in_transaction:
                self.database.execute("ROLLBACK")
        except BaseException:
            # a COMMIT that failed (disk full, say) leaves the transaction open: end it, so the
            # next writer does not inherit it
            if self.database._connection.in_transaction:
                self.database.execute("ROLLBACK")
            raise
        finally:
            self.database.lock.release()


class GroupCommit:
    """Writes from concurrent requests committed together: one transaction, so one disk sync,
    per batch, and each request answered only after the batch holding its write is committed.

    While a batch is being written (in a worker thread) new writes queue up and form the next
    batch, so under load the syncs per second stay few while every write is still durable
    before its response (the latency of one request is at most about two syncs).
    """

    def __init__(self, database: Database):
        self.database = database
        self._pending: list = []
        self._drainer = None

    async def write(self, statements: list[tuple[str, tuple]]) -> None:
        """Commit ``statements`` (one item of the next batch); raises its sqlite3 error."""
        loop = asyncio.get_running_loop()
        future = loop.create_future()
        self._pending.append((statements, future))
        if self._drainer is None:
            self._drainer = loop.create_task(self._drain())
        # shielded: a client that goes away does not cancel a write others share
        await asyncio.shield(future)

    async def _drain(self) -> None:
        try:
            while self._pending:
                batch, self._pending = self._pending, []
                try:
                    outcomes = await asyncio.to_thread(
                        self.database.write_batch, [statements for statements, _ in batch]
                    )
                except Exception as error:  # the whole batch failed (disk full, say)
                    outcomes = [error] * len(batch)
                for (_, future), outcome in zip(batch, outcomes, strict=True):
                    if future.done():
                        continue
                    if outcome is None:
                        future.set_result(None)
                    else:
                        future.set_exception(outcome)
        finally:
            self._drainer = None
