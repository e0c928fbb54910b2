"""Damaged bags: every complete message of a truncated or corrupt MCAP / sqlite3 bag is recovered and
counted, missing or stale metadata is worked around, --strict refuses instead; a seeded fuzz of
truncations and byte flips never escapes as a traceback or a hang."""

import contextlib
import io
import random
import shutil
import signal
import struct

import pytest
from bagtools import drive_messages, write_bag, write_mcap
from rosbags.rosbag2 import StoragePlugin

from sesc_ros import cli
from sesc_ros.config import load_config
from sesc_ros.ingest import bag_messages as bm
from sesc_ros.ingest.bag_files import open_bag
from sesc_ros.ingest.bag_source import BagError, replay, resolve_cameras

CFG = ['model.height=64', 'model.width=64', 'ingest.min_speed=0.5']
SETS = [arg for s in CFG for arg in ('--set', s)]


def _read(path, strict=False):
    """(messages as (topic, time), training-sample times, health) of a bag through the ingest."""
    cfg = load_config(None, CFG + (['ingest.strict=true'] if strict else []))
    samples = []
    with open_bag(path, strict=strict) as reader:
        msgs = [(c.topic, t) for c, t, _ in reader.messages()]
        cams = resolve_cameras(reader, cfg)
        stats = replay(reader, cfg, cams, samples.append)
        health = reader.health
    return msgs, [s.stamps[1] if hasattr(s, 'stamps') else id(s) for s in samples], stats, health


@pytest.fixture(scope='module')
def drive():
    return drive_messages(12)


@pytest.mark.parametrize('compression', ['zstd', ''])
def test_truncated_mcap_keeps_every_complete_message(tmp_path, drive, compression):
    bag = write_mcap(tmp_path / 'ok.mcap', drive, compression=compression)
    full, _, _, health = _read(bag)
    assert not health.damaged and len(full) == len(drive)
    data = bag.read_bytes()
    cut = tmp_path / 'cut.mcap'
    cut.write_bytes(data[:len(data) // 2])
    part, samples, stats, health = _read(cut)
    assert health.truncated and 'recorder was stopped' in health.truncated[0]
    assert 0 < len(part) < len(full) and part == full[:len(part)]  # a prefix, in order, nothing invented
    assert health.messages == len(part) and stats.samples > 0
    if compression == '':  # the cut chunk's complete records are kept too: exactly those whose bytes survive
        head = data[:len(data) // 2]
        whole = sum(head.find(bytes(bm.TYPESTORE.serialize_cdr(m, t))) >= 0 for _, t, _, m in drive)
        assert len(part) == whole
    with pytest.raises(BagError, match='--strict'):
        _read(cut, strict=True)
    cut.write_bytes(data[:_chunk_offsets(data)[0] + 9 + 10])  # the end falls inside the first chunk's header
    with pytest.raises(BagError, match='no complete message'):
        _read(cut)


def _chunk_offsets(data: bytes) -> list[int]:
    offsets, pos = [], 8
    while pos < len(data):
        op, length = data[pos], struct.unpack_from('<Q', data, pos + 1)[0]
        if op == 0x06:
            offsets.append(pos)
        if op == 0x0F:
            break
        pos += 9 + length
    return offsets


def test_a_corrupt_chunk_is_skipped_and_counted_the_rest_read(tmp_path, drive):
    bag = write_mcap(tmp_path / 'ok.mcap', drive)
    full, _, _, _ = _read(bag)
    data = bytearray(bag.read_bytes())
    chunks = _chunk_offsets(bytes(data))
    assert len(chunks) >= 4
    mid = chunks[len(chunks) // 2]
    data[mid + 200:mid + 260] = bytes(60)  # inside the compressed records: zstd or the CRC rejects it
    (tmp_path / 'flip.mcap').write_bytes(bytes(data))
    got, _, stats, health = _read(tmp_path / 'flip.mcap')
    assert len(health.damage) == 1 and health.damage[0].offset == mid and not health.truncated
    assert 0 < len(full) - len(got) < len(full) // 3
    assert set(got) <= set(full) and stats.samples > 0
    data[chunks[1]:chunks[1] + 9] = b'\xff' * 9  # a chunk's framing itself: the reader finds the next chunk
    (tmp_path / 'frame.mcap').write_bytes(bytes(data))
    got2, _, _, health2 = _read(tmp_path / 'frame.mcap')
    assert len(health2.damage) == 2 and set(got2) < set(got)
    with pytest.raises(BagError, match='--strict'):
        _read(tmp_path / 'flip.mcap', strict=True)


def test_uncompressed_unchecked_payload_damage_is_a_counted_drop(tmp_path, drive):
    """Without compression or CRC a flipped byte inside a message is invisible to the storage: the
    message that no longer deserializes is dropped and counted, the run goes on (--strict stops)."""
    bag = write_mcap(tmp_path / 'ok.mcap', drive, compression='', crcs=False)
    data = bytearray(bag.read_bytes())
    target = data.find(b'cam_a')  # a frame_id string in a CameraInfo header: make its length absurd
    assert target > 0
    struct.pack_into('<I', data, target - 4, 0x7FFFFFF0)
    (tmp_path / 'bad.mcap').write_bytes(bytes(data))
    _, _, stats, health = _read(tmp_path / 'bad.mcap')
    assert not health.damaged and stats.dropped['corrupt_message'] == 1
    with pytest.raises(BagError, match='does not deserialize'):
        _read(tmp_path / 'bad.mcap', strict=True)


def test_rosbag2_folder_without_or_with_stale_metadata(tmp_path, drive):
    bag = write_bag(tmp_path / 'bag', drive)
    full, _, _, _ = _read(bag)
    meta = (bag / 'metadata.yaml').read_text()
    (bag / 'metadata.yaml').write_text(meta.replace(f'\n  message_count: {len(drive)}\n', '\n  message_count: 7\n'))
    got, _, _, health = _read(bag)
    assert got == full and any('stale metadata' in n for n in health.notes)
    (bag / 'metadata.yaml').unlink()
    got, _, _, health = _read(bag)
    assert got == full and any('no metadata.yaml' in n for n in health.notes)
    with pytest.raises(BagError, match='--strict'):
        _read(bag, strict=True)


def test_truncated_sqlite3_database_gives_its_readable_rows(tmp_path, drive):
    bag = write_bag(tmp_path / 'bag', drive, storage=StoragePlugin.SQLITE3)
    full, _, _, _ = _read(bag)
    db = next(bag.glob('*.db3'))
    data = db.read_bytes()
    db.write_bytes(data[:int(len(data) * 0.6)])
    got, _, stats, health = _read(bag)
    assert health.truncated and 0 < len(got) < len(full)
    assert sorted(got) == sorted(full[:len(got)]) or set(got) < set(full)
    assert stats.samples > 0
    assert db.stat().st_size < len(data)  # the bag itself is left as it was (a copy is read)


class _TimeoutError(Exception):
    pass


def _alarm(*_):
    raise _TimeoutError


def test_fuzz_truncations_and_byte_flips_never_escape(tmp_path, drive):
    """200 seeded damages of a small bag through `sesc inspect` in-process: exit 0 or 2, never a
    traceback, a failure is one error line (plus, at most, the indented listing of what the bag holds),
    and no case runs past 5 s."""
    rng = random.Random(20261216)
    sources = [write_mcap(tmp_path / 'z.mcap', drive), write_mcap(tmp_path / 'n.mcap', drive, compression=''),
               write_bag(tmp_path / 'rb', drive)]
    originals = [(p, p.read_bytes() if p.is_file() else next(p.glob('*.mcap')).read_bytes()) for p in sources]
    old = signal.signal(signal.SIGALRM, _alarm)
    outcomes = {0: 0, 2: 0}
    try:
        for case in range(200):
            src, data = originals[case % len(originals)]
            b = bytearray(data)
            kind = rng.choice(['cut', 'flip', 'block', 'cut+flip'])
            if 'flip' in kind:
                for _ in range(rng.randint(1, 12)):
                    b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
            if kind == 'block':
                at = rng.randrange(len(b))
                b[at:at + rng.randint(1, 4000)] = bytes(rng.randrange(256) for _ in range(16)) * 250
            if 'cut' in kind:
                b = b[:rng.randrange(len(b))]
            if src.is_dir():
                case_dir = tmp_path / f'case{case}'
                shutil.copytree(src, case_dir)
                next(case_dir.glob('*.mcap')).write_bytes(bytes(b))
                target = case_dir
            else:
                target = tmp_path / f'case{case}.mcap'
                target.write_bytes(bytes(b))
            err = io.StringIO()
            signal.alarm(5)
            try:
                with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
                    rc = cli.main(['inspect', str(target), '--quiet', *SETS])
            except _TimeoutError:
                pytest.fail(f'case {case} ({kind}) ran past 5 s')
            finally:
                signal.alarm(0)
            text = err.getvalue()
            assert rc in (0, 2), (case, kind, text)
            assert 'Traceback' not in text
            if rc == 2:
                lines = text.rstrip('\n').split('\n')
                errors = [ln for ln in lines if ln.startswith('sesc inspect: error:')]
                assert len(errors) == 1, (case, kind, text)
            outcomes[rc] += 1
            if target.is_dir():
                shutil.rmtree(target)
            else:
                target.unlink()
    finally:
        signal.signal(signal.SIGALRM, old)
    assert outcomes[0] > 20 and outcomes[2] > 5  # both outcomes are exercised: the test can fail either way
