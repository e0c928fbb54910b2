"""Which reader opens which bag: rosbag2 folders (with or without a usable metadata.yaml) and bare
.mcap / .db3 files through the damage-tolerant readers, ROS 1 .bag through rosbags."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import yaml
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from .bag_health import BagHealth, StorageDamageError
from .errors import BagError
from .mcap_reader import McapReader
from .sqlite_reader import Sqlite3Reader

STORAGE_SUFFIXES = {'mcap': '.mcap', 'sqlite3': '.db3'}


class Ros1Reader:
    """rosbags' AnyReader for a ROS 1 bag, with the health record the other readers keep."""

    def __init__(self, path: Path) -> None:
        self.health = BagHealth()
        self._reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS1_NOETIC))

    def open(self) -> Ros1Reader:
        self._reader.open()
        self.connections = self._reader.connections
        self.health.messages = sum(c.msgcount for c in self.connections)
        return self

    def messages(self, connections=None):
        return self._reader.messages(connections=connections or self.connections)

    def deserialize(self, raw: bytes, msgtype: str) -> object:
        return self._reader.deserialize(raw, msgtype)

    def close(self) -> None:
        self._reader.close()


def _folder_files(folder: Path, notes: list[str]) -> tuple[str, list[Path], int | None]:
    """(storage, files, message count metadata.yaml claims) of a rosbag2 folder; metadata.yaml is
    trusted only as far as the files on disk agree with it."""
    meta, storage, listed, claimed = folder / 'metadata.yaml', '', [], None
    if meta.exists():
        try:
            info = yaml.safe_load(meta.read_text())['rosbag2_bagfile_information']
            storage = str(info.get('storage_identifier', ''))
            listed = [folder / str(f) for f in info.get('relative_file_paths', [])]
            claimed = int(info.get('message_count', 0))
        except Exception as exc:  # any YAML / shape error: read the storage files directly
            notes.append(f'{meta}: unreadable ({type(exc).__name__}); read the storage files directly')
    else:
        notes.append(f'{folder}: no metadata.yaml; read the storage files directly')
    if storage not in STORAGE_SUFFIXES:
        found = [s for s, suffix in STORAGE_SUFFIXES.items() if any(folder.glob(f'*{suffix}'))]
        if not found:
            raise BagError(f'bag: {folder} holds no .mcap or .db3 storage file')
        storage = found[0]
    on_disk = sorted(folder.glob(f'*{STORAGE_SUFFIXES[storage]}'))
    missing = [f.name for f in listed if not f.exists()]
    if missing:
        notes.append(f'metadata.yaml lists {", ".join(missing)}, which is missing (stale metadata)')
    files = [f for f in listed if f.exists()]
    extra = [f for f in on_disk if f not in files]
    if extra and listed:
        notes.append(f'also read {", ".join(f.name for f in extra)}, which metadata.yaml does not list')
    return storage, files + extra, claimed


@contextmanager
def open_bag(path: str | Path, strict: bool = False) -> Iterator:
    """An open reader for any supported bag. Damage (a truncated or corrupt file, missing or stale
    metadata) is recovered from and recorded in ``reader.health``; ``strict`` refuses it instead.
    Failures to open become one BagError line."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'bag: {path} does not exist')
    notes: list[str] = []
    claimed = None
    if path.is_dir():
        storage, files, claimed = _folder_files(path, notes)
    elif path.suffix == '.bag':
        storage, files = 'ros1', [path]
    else:
        storage, files = ('sqlite3' if path.suffix == '.db3' else 'mcap'), [path]
    reader = {'mcap': McapReader, 'sqlite3': Sqlite3Reader}.get(storage)
    try:
        opened = reader(files).open() if reader else Ros1Reader(path).open()
    except StorageDamageError as exc:
        raise BagError(f'bag: cannot open {path}: {exc}') from None
    except Exception as exc:  # rosbags raises several reader error types
        hint = ' (an unindexed ROS 1 bag: run `rosbag reindex` on it first)' if 'index' in str(exc) else ''
        raise BagError(f'bag: cannot open {path}: {exc}{hint}') from None
    health = opened.health
    if claimed is not None and not health.damaged and claimed != health.messages:
        notes.append(f'metadata.yaml says {claimed} messages, the files hold {health.messages} (stale metadata)')
    health.notes = notes + health.notes
    try:
        if strict and (health.damaged or notes):
            raise BagError(f'bag: {path} is damaged and --strict is set: ' + health.summary().replace('\n', '; '))
        if not health.messages:
            raise BagError(f'bag: {path} holds no complete message'
                           + (': ' + health.summary().replace('\n', '; ') if health.damaged else ''))
        yield opened
    finally:
        opened.close()
