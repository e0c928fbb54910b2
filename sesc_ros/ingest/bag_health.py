"""What a bag's files held, for every reader: complete or truncated, damaged stretches, messages
recovered; and the connection record that the readers share."""

from __future__ import annotations

from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from typing import Protocol


class StorageDamageError(Exception):
    """Bytes that do not parse as the records they claim to be."""


@dataclass
class Damage:
    """One damaged stretch of a file: where, how long, what was lost."""

    file: str
    offset: int
    length: int
    what: str

    def describe(self) -> str:
        if not self.length:  # a database: no byte range to give
            return f'{self.file}: {self.what}'
        return f'{self.file} bytes {self.offset}-{self.offset + self.length}: {self.what}'


@dataclass
class BagHealth:
    """What a bag's files held: complete or truncated, damaged stretches, messages recovered."""

    messages: int = 0
    truncated: list[str] = field(default_factory=list)   # one line per file that ends early
    damage: list[Damage] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)       # e.g. metadata.yaml missing or stale

    @property
    def damaged(self) -> bool:
        return bool(self.truncated or self.damage)

    def summary(self) -> str:
        """One line per finding; empty for an intact bag."""
        lines = list(self.notes) + list(self.truncated)
        lines += [f'skipped {d.describe()}' for d in self.damage]
        if self.damaged:
            lines.append(f'recovered {self.messages} complete messages')
        return '\n'.join(lines)

    def as_dict(self) -> dict:
        return {'messages': self.messages, 'truncated': self.truncated, 'notes': self.notes,
                'damage': [d.__dict__ for d in self.damage]}


@dataclass
class Connection:
    """A channel of the bag: the fields of rosbags' Connection that ingest reads."""

    id: int
    topic: str
    msgtype: str
    msgcount: int = 0


class BagReader(Protocol):
    """What every reader that ``bag_files.open_bag`` yields offers (the subset of rosbags' AnyReader
    that ingest uses, plus the health record)."""

    connections: list
    health: BagHealth

    def messages(self, connections: Iterable | None = None) -> Iterator[tuple]: ...

    def deserialize(self, raw: bytes, msgtype: str) -> object: ...
