"""A damage-tolerant MCAP reader: every complete message of a file whose recorder died (no summary,
no footer) or whose middle is corrupt, with an account of what was lost (`BagHealth`).

rosbags needs an MCAP's footer to open it and aborts at the first bad chunk; the MCAP format's own
framing (opcode, length, content; chunks with their time range and CRC) lets a reader walk the data
section record by record instead, skip what does not parse and find the next chunk by its header.
The reader offers the subset of rosbags' AnyReader that ingest uses: ``connections``,
``messages(connections)`` in log-time order, ``deserialize(raw, msgtype)``.
"""

from __future__ import annotations

import functools
import heapq
import mmap
import struct
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from lz4.frame import decompress as lz4_decompress
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from .bag_health import BagHealth, Connection, Damage, StorageDamageError

try:
    from compression import zstd  # type: ignore[import-not-found]  # Python >= 3.14
except ImportError:
    from backports import zstd

MAGIC = b'\x89MCAP0\r\n'
OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK, OP_DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0F
MAX_OPCODE = 0x0F
_U16, _U32, _U64 = struct.Struct('<H'), struct.Struct('<I'), struct.Struct('<Q')
_CHUNK_HEAD = struct.Struct('<QQQI')       # start time, end time, uncompressed size, uncompressed CRC
_MESSAGE_HEAD = struct.Struct('<HIQQ')     # channel id, sequence, log time, publish time
COMPRESSIONS = ('', 'zstd', 'lz4')


@dataclass
class _Segment:
    """A chunk (or a run of messages outside chunks) that parsed: where it is and its time range."""

    file: int
    offset: int        # of the chunk record's content (after opcode and length); loose: first record
    length: int
    start: int
    end: int
    loose: bool = False


class McapReader:
    """Messages of one or more MCAP files (a split rosbag2 bag), surviving truncation and corruption."""

    def __init__(self, paths: list[Path]) -> None:
        self.paths = [Path(p) for p in paths]
        self.health = BagHealth()
        self.typestore = jazzy_typestore()
        self._files: list[tuple[object, mmap.mmap | bytes]] = []
        self._schemas: dict[tuple[int, int], tuple[str, str, bytes]] = {}
        self._channels: dict[tuple[int, int], Connection] = {}
        self._segments: list[_Segment] = []
        self.connections: list[Connection] = []
        self._orphans = 0  # messages on a channel that no readable record defines

    # -- opening: one scan over every file --------------------------------------------------------
    def open(self) -> McapReader:
        for i, path in enumerate(self.paths):
            fh = open(path, 'rb')  # noqa: SIM115 (kept open with the map; closed in close())
            size = path.stat().st_size
            buf: mmap.mmap | bytes = mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) if size else b''
            self._files.append((fh, buf))
            if buf[:8] != MAGIC:
                raise StorageDamageError(f'{path}: not an MCAP file (no MCAP magic at the start)')
            self._read_summary_definitions(i, buf)
            self._scan(i, buf)
            if self._orphans:
                self.health.damage.append(Damage(path.name, 0, 0, f'{self._orphans} messages on channels whose '
                                                 'definition was in a damaged part (unattributable)'))
                self._orphans = 0
        by_topic: dict[tuple[str, str], Connection] = {}
        for key, conn in list(self._channels.items()):  # a split bag repeats its channels in every file
            first = by_topic.setdefault((conn.topic, conn.msgtype), conn)
            if first is not conn:
                first.msgcount += conn.msgcount
                self._channels[key] = first
        self.connections = sorted(by_topic.values(), key=lambda c: c.id)
        self.health.messages = sum(c.msgcount for c in self.connections)
        self._register_types()
        return self

    def close(self) -> None:
        for fh, buf in self._files:
            if isinstance(buf, mmap.mmap):
                buf.close()
            fh.close()  # type: ignore[attr-defined]
        self._files = []

    def __enter__(self) -> McapReader:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _scan(self, file: int, buf: mmap.mmap | bytes) -> None:
        """Walk the data section record by record; chunks are parsed (and their CRC checked) here so
        that a damaged one is known, counted and skipped before replay starts."""
        name, size, pos = self.paths[file].name, len(buf), len(MAGIC)
        loose: _Segment | None = None
        while pos < size:
            if size - pos < 9:
                self.health.truncated.append(f'{name}: ends {size - pos} bytes into a record header '
                                             f'at byte {pos} of {size} (no summary: the recorder was stopped)')
                return
            op, length = buf[pos], _U64.unpack_from(buf, pos + 1)[0]
            if op in (OP_DATA_END, OP_FOOTER) and length <= size - pos - 9:
                return  # the summary section after it only repeats what the data section held
            if op == OP_CHUNK and length > size - pos - 9 and self._resync(file, buf, pos + 1) is None:
                kept = self._salvage_cut_chunk(file, buf, pos + 9)
                self.health.truncated.append(
                    f'{name}: ends inside a chunk at byte {pos} of {size} ({size - pos} of its {9 + length} '
                    f'bytes; kept its {kept} complete messages; no summary: the recorder was stopped)')
                return
            content = pos + 9
            try:
                if op == 0 or op > MAX_OPCODE or length > size - content:
                    raise StorageDamageError('unreadable record framing')
                if op == OP_CHUNK:
                    self._scan_chunk(file, buf, content, length)
                    loose = None
                elif op == OP_MESSAGE:
                    t = self._count_message(file, buf, content, length)
                    loose = self._extend_loose(loose, file, pos, content + length, t)
                else:
                    self._read_definition(file, op, buf, content, length)
                pos = content + length
            except StorageDamageError as exc:  # do not trust its length: find the next chunk that checks out
                nxt = self._resync(file, buf, pos + 1)
                if nxt is None and 0 < op <= MAX_OPCODE and length > size - content:
                    self.health.truncated.append(f'{name}: ends inside a record at byte {pos} of {size} '
                                                 f'(no summary: the recorder was stopped)')
                    return
                end = size if nxt is None else nxt
                self.health.damage.append(Damage(name, pos, end - pos, str(exc)))
                pos, loose = end, None

    def _salvage_cut_chunk(self, file: int, buf: mmap.mmap | bytes, content: int) -> int:
        """The complete messages of an uncompressed chunk that the end of the file cut (a compressed
        one cannot be read in part); they become a loose segment. Returns how many."""
        seg, kept = None, 0
        try:  # (a file cut inside the chunk's own header has no records to keep)
            p = content + _CHUNK_HEAD.size
            clen = _U32.unpack_from(buf, p)[0]
            if clen != 0:
                return 0
            p += 4 + 8
            for op, q, n in self._records(buf, p):
                if op == OP_MESSAGE:
                    t = self._count_message(file, buf, q, n)
                    kept += 1
                    seg = self._extend_loose(seg, file, p, q + n, t)
                else:
                    self._read_definition(file, op, buf, q, n)
        except (StorageDamageError, struct.error):
            pass
        return kept

    def _extend_loose(self, seg: _Segment | None, file: int, first: int, end: int, t: int) -> _Segment:
        """A run of messages read straight from the file (outside chunks, or the complete part of a
        cut chunk): started at record offset ``first`` when new, extended to ``end`` and time ``t``."""
        if seg is None:
            seg = _Segment(file, first, 0, t, t, loose=True)
            self._segments.append(seg)
        seg.length = end - seg.offset
        seg.start, seg.end = min(seg.start, t), max(seg.end, t)
        return seg

    def _resync(self, file: int, buf: mmap.mmap | bytes, pos: int) -> int | None:
        """The offset of the next chunk record that parses completely, or None."""
        while True:
            pos = buf.find(bytes([OP_CHUNK]), pos)
            if pos < 0 or pos + 9 + 40 > len(buf):
                return None
            length = _U64.unpack_from(buf, pos + 1)[0]
            if 40 <= length <= len(buf) - pos - 9:
                try:
                    self._chunk_records(buf, pos + 9, length)
                    return pos
                except StorageDamageError:
                    pass
            pos += 1

    # -- record parsing ---------------------------------------------------------------------------
    @staticmethod
    def _chunk_records(buf: mmap.mmap | bytes, content: int, length: int) -> tuple[int, int, bytes | memoryview]:
        """(start time, end time, decompressed records) of a chunk; StorageDamageError when it does not check out."""
        end = content + length
        start_t, end_t, usize, crc = _CHUNK_HEAD.unpack_from(buf, content)
        p = content + _CHUNK_HEAD.size
        clen = _U32.unpack_from(buf, p)[0]
        if clen > 8:
            raise StorageDamageError('chunk header: implausible compression name')
        compression = bytes(buf[p + 4:p + 4 + clen]).decode('ascii', 'replace')
        p += 4 + clen
        rlen = _U64.unpack_from(buf, p)[0]
        p += 8
        if compression not in COMPRESSIONS or p + rlen != end or start_t > end_t:
            raise StorageDamageError('chunk header does not match its record length')
        raw = memoryview(buf)[p:p + rlen]
        try:
            if compression == 'zstd':
                data: bytes | memoryview = zstd.decompress(raw)
            elif compression == 'lz4':
                data = lz4_decompress(raw)
            else:
                data = raw
        except Exception as exc:  # zstd / lz4 raise their own error types on corrupt frames
            raise StorageDamageError(f'chunk does not decompress ({compression}: {exc})') from None
        if len(data) != usize:
            raise StorageDamageError(f'chunk decompresses to {len(data)} bytes, its header says {usize}')
        if crc and zlib.crc32(data) != crc:
            raise StorageDamageError('chunk CRC mismatch (corrupt content)')
        return start_t, end_t, data

    @staticmethod
    def _records(data: bytes | memoryview | mmap.mmap, start: int = 0,
                 end: int | None = None) -> Iterator[tuple[int, int, int]]:
        """(opcode, content offset, content length) of consecutive records; StorageDamageError at bad framing."""
        end = len(data) if end is None else end
        pos = start
        while pos < end:
            if end - pos < 9:
                raise StorageDamageError(f'record header cut at byte {pos}')
            op, length = data[pos], _U64.unpack_from(data, pos + 1)[0]
            if op == 0 or op > MAX_OPCODE or length > end - pos - 9:
                raise StorageDamageError(f'unreadable record framing at byte {pos} of the chunk')
            yield op, pos + 9, length
            pos += 9 + length

    def _scan_chunk(self, file: int, buf: mmap.mmap | bytes, content: int, length: int) -> None:
        start_t, end_t, data = self._chunk_records(buf, content, length)
        kept = 0
        try:
            for op, p, n in self._records(data):
                if op == OP_MESSAGE:
                    self._count_message(file, data, p, n)
                    kept += 1
                else:
                    self._read_definition(file, op, data, p, n)
        except StorageDamageError as exc:  # keep the messages before the damage; they are whole records
            if not kept:
                raise
            self.health.damage.append(Damage(self.paths[file].name, content - 9, 9 + length,
                                             f'{exc}; kept the {kept} messages before it'))
        self._segments.append(_Segment(file, content, length, start_t, end_t))

    def _count_message(self, file: int, data, p: int, n: int) -> int:
        if n < _MESSAGE_HEAD.size:
            raise StorageDamageError(f'message record of {n} bytes')
        cid, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, p)
        conn = self._channels.get((file, cid))
        if conn is None:
            self._orphans += 1
        else:
            conn.msgcount += 1
        return log_time

    def _read_summary_definitions(self, file: int, buf: mmap.mmap | bytes) -> None:
        """Schemas and channels from the summary section of a file that has its footer: a writer
        defines a channel in the chunk of its first message, so a damaged early chunk would otherwise
        orphan every later message of that channel."""
        footer = len(buf) - len(MAGIC) - 9 - 20
        if footer < len(MAGIC) or buf[-len(MAGIC):] != MAGIC or buf[footer] != OP_FOOTER:
            return
        start = _U64.unpack_from(buf, footer + 9)[0]
        if not len(MAGIC) <= start < footer:
            return
        try:
            for op, p, n in self._records(buf, start, footer):
                self._read_definition(file, op, buf, p, n)
        except StorageDamageError:
            return  # a damaged summary: the data section's own definitions still count

    def _read_definition(self, file: int, op: int, data, p: int, n: int) -> None:
        """Schema and channel records (others in the data section carry nothing ingest needs)."""
        if op not in (OP_SCHEMA, OP_CHANNEL):
            return
        try:
            rec = bytes(data[p:p + n])
            if op == OP_SCHEMA:
                sid = _U16.unpack_from(rec, 0)[0]
                name, q = _string(rec, 2)
                encoding, q = _string(rec, q)
                dlen = _U32.unpack_from(rec, q)[0]
                self._schemas[(file, sid)] = (name, encoding, rec[q + 4:q + 4 + dlen])
            else:
                cid, sid = struct.unpack_from('<HH', rec, 0)
                topic, q = _string(rec, 4)
                if (file, cid) not in self._channels:
                    schema = self._schemas.get((file, sid))
                    if schema is None:
                        raise StorageDamageError(f'channel {topic!r} refers to schema {sid}, which no record defines')
                    self._channels[(file, cid)] = Connection(len(self._channels) + 1, topic, schema[0])
        except (struct.error, UnicodeDecodeError) as exc:
            what = 'schema' if op == OP_SCHEMA else 'channel'
            raise StorageDamageError(f'unreadable {what} record ({exc})') from None

    def _register_types(self) -> None:
        custom = [(n, e, t) for n, e, t in self._schemas.values() if n not in self.typestore.fielddefs]
        if custom:  # a store of its own: the shared one stays the plain Jazzy set
            self.typestore = get_typestore(Stores.ROS2_JAZZY)
        for name, encoding, text in custom:
            register_definition(self.typestore, name, encoding, text.decode('utf-8', 'replace'))

    # -- reading ----------------------------------------------------------------------------------
    def _segment_messages(self, seg: _Segment, wanted: set[int]) -> list[tuple[int, int, Connection, bytes]]:
        """(log time, offset, connection, raw) of one segment's wanted messages, in log-time order."""
        buf = self._files[seg.file][1]
        if seg.loose:
            data, records = buf, self._records(buf, seg.offset, seg.offset + seg.length)
        else:
            data = self._chunk_records(buf, seg.offset, seg.length)[2]
            records = self._records(data)
        out = []
        try:
            for op, p, n in records:
                if op != OP_MESSAGE or n < _MESSAGE_HEAD.size:
                    continue
                cid, _, log_time, _ = _MESSAGE_HEAD.unpack_from(data, p)
                conn = self._channels.get((seg.file, cid))
                if conn is not None and conn.id in wanted:
                    out.append((log_time, p, conn, bytes(data[p + _MESSAGE_HEAD.size:p + n])))
        except StorageDamageError:
            pass  # counted by the scan: the messages before the damage are the ones it kept
        out.sort(key=lambda m: (m[0], m[1]))
        return out

    def messages(self, connections: Iterable[Connection] | None = None) -> Iterator[tuple[Connection, int, bytes]]:
        """(connection, log time ns, raw CDR) in log-time order; a chunk is read only when the merge
        reaches its start time, so memory holds the chunks that overlap in time, not the bag."""
        wanted = {c.id for c in (self.connections if connections is None else connections)}
        segments = sorted(self._segments, key=lambda s: (s.start, s.file, s.offset))
        heap: list[tuple] = []  # (log time, file, segment offset, record offset, connection, raw, rest)
        i = 0
        while heap or i < len(segments):
            while i < len(segments) and (not heap or segments[i].start <= heap[0][0]):
                seg = segments[i]
                it = iter(self._segment_messages(seg, wanted))
                i += 1
                for t, p, conn, raw in it:  # ties in log time: file order, as rosbags yields them
                    heapq.heappush(heap, (t, seg.file, seg.offset, p, conn, raw, it))
                    break
            if not heap:
                continue
            t, file, offset, _, conn, raw, it = heapq.heappop(heap)
            yield conn, t, raw
            for t, p, conn, raw in it:
                heapq.heappush(heap, (t, file, offset, p, conn, raw, it))
                break

    def deserialize(self, raw: bytes, msgtype: str) -> object:
        return self.typestore.deserialize_cdr(raw, msgtype)


def _string(rec: bytes, q: int) -> tuple[str, int]:
    n = _U32.unpack_from(rec, q)[0]
    if q + 4 + n > len(rec):
        raise StorageDamageError('string runs past its record')
    return rec[q + 4:q + 4 + n].decode('utf-8'), q + 4 + n


@functools.cache
def jazzy_typestore():
    """One shared Jazzy type store: rosbags compiles a (de)serializer per type and store, which costs
    more than reading a small bag; bags with custom types get a store of their own."""
    return get_typestore(Stores.ROS2_JAZZY)


def register_definition(typestore, name: str, encoding: str, text: str) -> None:
    """A message definition the bag carries and the Jazzy type store lacks (a custom message);
    one that does not parse is left out (its messages then fail to deserialize, counted)."""
    if encoding != 'ros2msg' or name in typestore.fielddefs:
        return
    types: dict = {}
    parts = text.split('\n' + '=' * 80 + '\n')
    try:
        types.update(get_types_from_msg(parts[0], name))
        for part in parts[1:]:
            header, _, body = part.partition('\n')
            if header.startswith('MSG: '):
                types.update(get_types_from_msg(body, header[5:].strip()))
        typestore.register(types)
    except Exception:  # rosbags raises several parser error types
        return
