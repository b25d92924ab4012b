"""bag/recovery: the crash-recovery scan's policy on top of the mcap package's decoding — read to
a torn or invalid tail, skip a chunk that fails its CRC, keep everything valid before."""

from __future__ import annotations

from mcap.reader import make_reader
from test_bag_format import mcap_file, write_sample_bag

from delay_rl_ros.bag import open_bag


def _chunks(path):
    with open(path, "rb") as fh:
        return sorted(make_reader(fh).get_summary().chunk_indexes,
                      key=lambda c: c.chunk_start_offset)


def _without_summary(path, chunks) -> bytes:
    """The file's data up to the end of its last chunk: what a killed recorder leaves."""
    last = chunks[-1]
    return path.read_bytes()[:last.chunk_start_offset + last.chunk_length]


def test_garbage_after_the_last_chunk_ends_the_scan_and_keeps_every_message(tmp_path):
    bag = tmp_path / "garbage_tail"
    written = write_sample_bag(bag, per_type=20, max_cache_messages=30, compression="zstd")
    path = mcap_file(bag)
    data = _without_summary(path, _chunks(path))
    path.write_bytes(data + b"\x00" * 9 + b"not a record")  # opcode 0x00 is undefined
    (bag / "metadata.yaml").unlink()
    with open_bag(path) as r:
        assert r.truncated and not r.indexed
        assert r.message_count == len(written)
        assert [m.log_time_ns for m in r.messages()] == [w[2] for w in written]
        assert any("invalid record at offset" in w for w in r.warnings), r.warnings


def test_a_chunk_failing_its_crc_is_skipped_and_the_others_are_read(tmp_path):
    """Uncompressed chunks: a flipped byte decompresses fine, only mcap's CRC check sees it."""
    bag = tmp_path / "crc"
    written = write_sample_bag(bag, per_type=20, max_cache_messages=30, compression="none")
    path = mcap_file(bag)
    chunks = _chunks(path)
    assert len(chunks) >= 3
    data = bytearray(_without_summary(path, chunks))
    bad = chunks[1]
    data[bad.chunk_start_offset + bad.chunk_length - 5] ^= 0x01  # inside the last message's data
    path.write_bytes(bytes(data))
    (bag / "metadata.yaml").unlink()
    with open_bag(path) as r:
        assert len(r.corrupt_chunks) == 1, r.warnings
        assert f"offset {bad.chunk_start_offset}" in r.corrupt_chunks[0]
        assert "crc" in r.corrupt_chunks[0].lower()
        kept = [m.log_time_ns for m in r.messages()]
    lost = [w[2] for w in written if bad.message_start_time <= w[2] <= bad.message_end_time]
    assert 0 < len(lost) < len(written)
    assert kept == [w[2] for w in written if w[2] not in set(lost)]


def test_a_record_cut_off_by_the_end_of_the_file_is_the_torn_tail(tmp_path):
    bag = tmp_path / "torn"
    written = write_sample_bag(bag, per_type=20, max_cache_messages=30, compression="zstd")
    path = mcap_file(bag)
    chunks = _chunks(path)
    keep = chunks[-2]
    data = path.read_bytes()
    path.write_bytes(data[:chunks[-1].chunk_start_offset + 20])  # 11 bytes into the last chunk
    (bag / "metadata.yaml").unlink()
    with open_bag(path) as r:
        assert r.truncated and not r.corrupt_chunks
        assert any("is cut off" in w for w in r.warnings), r.warnings
        assert [m.log_time_ns for m in r.messages()] == \
            [w[2] for w in written if w[2] <= keep.message_end_time]
