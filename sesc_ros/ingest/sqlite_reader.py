"""A damage-tolerant reader of rosbag2 sqlite3 storage (.db3): every row that a truncated or
corrupt database still gives, with or without metadata.yaml, and an account of what was lost."""

from __future__ import annotations

import shutil
import sqlite3
import struct
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path

from rosbags.typesys import Stores, get_typestore

from .bag_health import BagHealth, Connection, Damage, StorageDamageError
from .mcap_reader import jazzy_typestore, register_definition


class Sqlite3Reader:
    """Messages of one or more .db3 files in log-time order (rowid order once a database is damaged)."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = [Path(p) for p in paths]
        self.health = BagHealth()
        self.typestore = jazzy_typestore()
        self.connections: list[Connection] = []
        self._dbs: list[sqlite3.Connection] = []
        self._ids: list[dict[int, Connection]] = []  # per file: topics.id -> connection
        self._damaged: list[bool] = []
        self._tmp: tempfile.TemporaryDirectory | None = None

    def _readable(self, path: Path) -> Path:
        """The database itself, or (when the file ends before the page count its header gives: the
        recorder died) a copy of its complete pages with the header's page count made to match,
        which SQLite then reads up to the missing pages."""
        with open(path, 'rb') as fh:
            header = fh.read(100)
        if len(header) < 100 or not header.startswith(b'SQLite format 3\x00'):
            raise StorageDamageError(f'{path}: not an SQLite database')
        page = struct.unpack_from('>H', header, 16)[0]
        page = 65536 if page == 1 else page
        pages, size = struct.unpack_from('>I', header, 28)[0], path.stat().st_size
        if size >= page * pages:
            return path
        whole = size // page
        self.health.truncated.append(f'{path.name}: ends at byte {size} of the {page * pages} its header '
                                     f'gives ({whole} of {pages} pages; the recorder was stopped)')
        self._damaged[-1] = True
        if self._tmp is None:
            self._tmp = tempfile.TemporaryDirectory(prefix='sesc-db3-')
        copy = Path(self._tmp.name) / f'{len(self._damaged)}-{path.name}'
        with open(path, 'rb') as src, open(copy, 'wb') as dst:
            shutil.copyfileobj(src, dst)
        with open(copy, 'r+b') as fh:
            fh.truncate(whole * page)
            fh.seek(28)
            fh.write(struct.pack('>I', whole))
        return copy

    def open(self) -> Sqlite3Reader:
        by_topic: dict[tuple[str, str], Connection] = {}
        for path in self.paths:
            self._damaged.append(False)
            try:
                db = sqlite3.connect(f'file:{self._readable(path)}?mode=ro&immutable=1', uri=True)
                topics = db.execute('SELECT id, name, type FROM topics').fetchall()
            except sqlite3.DatabaseError as exc:
                raise StorageDamageError(f'{path}: not a readable rosbag2 sqlite3 database ({exc})') from None
            self._dbs.append(db)
            with_defs = db.execute("SELECT 1 FROM sqlite_master WHERE name='message_definitions'").fetchone()
            if with_defs:
                defs = db.execute('SELECT topic_type, encoding, encoded_message_definition '
                                  'FROM message_definitions').fetchall()
                custom = [d for d in defs if d[0] not in self.typestore.fielddefs]
                if custom and self.typestore is jazzy_typestore():  # a store of its own for custom types
                    self.typestore = get_typestore(Stores.ROS2_JAZZY)
                for name, encoding, text in custom:
                    register_definition(self.typestore, name, encoding, text)
            ids = {}
            for tid, topic, msgtype in topics:
                conn = by_topic.setdefault((topic, msgtype), Connection(len(by_topic) + 1, topic, msgtype))
                ids[tid] = conn
            self._ids.append(ids)
            for tid, n in self._counts(db, path):
                if tid in ids:
                    ids[tid].msgcount += n
        self.connections = sorted(by_topic.values(), key=lambda c: c.id)
        self.health.messages = sum(c.msgcount for c in self.connections)
        return self

    def _counts(self, db: sqlite3.Connection, path: Path) -> list[tuple[int, int]]:
        if not self._damaged[-1]:
            try:
                return db.execute('SELECT topic_id, COUNT(*) FROM messages GROUP BY topic_id').fetchall()
            except sqlite3.DatabaseError:
                self._damaged[-1] = True
        counts: dict[int, int] = {}  # damaged: count what a rowid scan still gives
        for tid, _, _ in self._scan(db, path, record=True):
            counts[tid] = counts.get(tid, 0) + 1
        return list(counts.items())

    def _scan(self, db: sqlite3.Connection, path: Path, record: bool = False) -> Iterator[tuple[int, int, bytes]]:
        """Rows in rowid (recording) order until the database stops giving them; the batch that
        meets the damage is re-read row by row so that no readable row before it is lost."""
        last, n, batch = -1, 0, 256
        while True:
            try:
                rows = db.execute('SELECT id, topic_id, timestamp, data FROM messages WHERE id > ? '
                                  'ORDER BY id LIMIT ?', (last, batch)).fetchall()
            except sqlite3.DatabaseError as exc:
                if batch > 1:
                    batch = 1
                    continue
                if record and not any(t.startswith(f'{path.name}:') for t in self.health.truncated):
                    self.health.damage.append(Damage(path.name, 0, 0, f'rows after row {last} ({n} read) are '
                                                     f'unreadable: {exc}'))
                return
            if not rows:
                return
            for rowid, tid, t, data in rows:
                last, n = rowid, n + 1
                yield tid, t, data

    def messages(self, connections: Iterable[Connection] | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        wanted = {c.id for c in (self.connections if connections is None else connections)}
        for db, path, ids, damaged in zip(self._dbs, self.paths, self._ids, self._damaged, strict=True):
            tids = [tid for tid, c in ids.items() if c.id in wanted]
            if not tids:
                continue
            rows: Iterable[tuple[int, int, bytes]]
            if damaged:
                rows = self._scan(db, path)
            else:
                marks = ','.join('?' * len(tids))
                rows = db.execute(f'SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({marks}) '
                                  'ORDER BY timestamp', tids)
            try:
                for tid, t, data in rows:
                    if tid in ids and ids[tid].id in wanted:
                        yield ids[tid], t, data
            except sqlite3.DatabaseError as exc:  # damage that counting did not reach (an index page)
                self.health.truncated.append(f'{path.name}: reading stopped at a damaged page: {exc}')

    def deserialize(self, raw: bytes, msgtype: str) -> object:
        return self.typestore.deserialize_cdr(raw, msgtype)

    def close(self) -> None:
        for db in self._dbs:
            db.close()
        self._dbs = []
        if self._tmp is not None:
            self._tmp.cleanup()
            self._tmp = None

    def __enter__(self) -> Sqlite3Reader:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()
