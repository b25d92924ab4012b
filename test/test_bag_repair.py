"""``bag repair`` never destroys the only copy and refuses to keep less than it drops; ``bag
info`` exits 2 on a bag with no readable message (issue 9, "Found" 9)."""

from __future__ import annotations

import hashlib
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from cli_in_process import run_cli
from mcap.reader import make_reader
from test_bag_format import mcap_file, write_sample_bag, write_torn_bag

from delay_rl_ros.bag import BagError, open_bag, repair_bag

REPO = Path(__file__).resolve().parents[1]


def _cli_process(*args: str) -> subprocess.CompletedProcess:
    """``delay-rl bag *args`` in a real process (one test here; the others run it in-process)."""
    return subprocess.run([sys.executable, "-m", "delay_rl_ros.cli.main", "bag", *args],
                          capture_output=True, text=True, cwd=REPO, timeout=60)


def _cli(*args: str) -> subprocess.CompletedProcess:
    """``delay-rl bag *args`` in this process (cli_in_process)."""
    return run_cli("bag", *args)


def _digests(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def _flip_bytes_in_every_chunk(path: Path, seed: int = 7) -> None:
    """The issue's case: a few flipped bytes in each chunk (and so in the summary's CRC)."""
    with open(path, "rb") as fh:
        chunks = make_reader(fh).get_summary().chunk_indexes
    data = bytearray(path.read_bytes())
    rng = np.random.default_rng(seed)
    for c in chunks:
        for off in rng.integers(c.chunk_start_offset + 40,
                                c.chunk_start_offset + c.chunk_length, 3):
            data[off] ^= 0xFF
    data[len(data) - 200] ^= 0xFF  # the summary too: it can no longer be trusted
    path.write_bytes(bytes(data))


@pytest.fixture
def corrupt_bag(tmp_path):
    bag = tmp_path / "corrupt"
    write_sample_bag(bag, per_type=40, max_cache_messages=30)
    _flip_bytes_in_every_chunk(mcap_file(bag))
    return bag


def test_repair_refuses_to_keep_less_than_it_drops_and_writes_nothing(corrupt_bag):
    before = _digests(corrupt_bag)
    with pytest.raises(BagError, match="would keep .* and drop .*nothing written"):
        repair_bag(corrupt_bag)
    proc = _cli_process("repair", str(corrupt_bag))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "--force" in proc.stderr
    assert _digests(corrupt_bag) == before  # not a byte changed, nothing added


def test_a_flipped_length_field_is_a_corrupt_chunk_not_a_traceback(tmp_path):
    # the reliability bench's damage to the shipped sample bag: one flip lands in a chunk's
    # length field, and mcap's read of that many bytes raised OverflowError (a traceback)
    bag = tmp_path / "flipped"
    shutil.copytree(REPO / "bags" / "sample" / "run", bag)
    mcap = bag / "run_0.mcap"
    _flip_bytes_in_every_chunk(mcap, seed=1)
    before = _digests(bag)
    refused = _cli("repair", str(bag))
    assert refused.returncode == 2 and "Traceback" not in refused.stderr, refused.stderr
    assert len(refused.stderr.strip().splitlines()) == 1 and _digests(bag) == before
    forced = _cli("repair", "--force", str(bag))
    assert forced.returncode == 0, forced.stderr
    assert _digests(bag)["run_0.mcap.orig"] == before["run_0.mcap"]


def test_forced_repair_keeps_the_original_beside_the_result(corrupt_bag):
    before = _digests(corrupt_bag)
    proc = _cli("repair", "--force", str(corrupt_bag))
    assert proc.returncode == 0, proc.stderr
    after = _digests(corrupt_bag)
    name = mcap_file(corrupt_bag).name
    assert after[name + ".orig"] == before[name]  # the original, byte for byte
    assert after["metadata.yaml.orig"] == before["metadata.yaml"]
    assert "dropped" in proc.stdout and "original kept as" in proc.stdout
    last = proc.stdout.strip().splitlines()[-1]
    assert last.endswith("dropped") and "messages kept" in last
    with open_bag(corrupt_bag) as r:  # the .orig files are not part of the bag
        assert r.files == [mcap_file(corrupt_bag)]


def test_repair_of_a_crash_cut_bag_goes_ahead_reports_and_keeps_the_original(tmp_path):
    bag = tmp_path / "cut"
    write_sample_bag(bag, per_type=40, max_cache_messages=30)
    path = mcap_file(bag)
    with open(path, "rb") as fh:
        chunks = sorted(make_reader(fh).get_summary().chunk_indexes,
                        key=lambda c: c.chunk_start_offset)
    cut = chunks[4].chunk_start_offset + chunks[4].chunk_length // 2
    path.write_bytes(path.read_bytes()[:cut])
    (bag / "metadata.yaml").unlink()
    original = hashlib.sha256(path.read_bytes()).hexdigest()
    report = repair_bag(bag)
    assert report.kept == 120
    assert report.files[0].dropped_bytes == cut - chunks[4].chunk_start_offset
    assert report.dropped is None  # a cut file no longer says how many it held
    backup = report.files[0].backup
    assert backup == path.with_name(path.name + ".orig")
    assert hashlib.sha256(backup.read_bytes()).hexdigest() == original
    assert report.metadata_backup is None  # there was no metadata.yaml to keep
    # a second damage and repair keeps the first backup and adds .orig.1
    path.write_bytes(path.read_bytes()[:-100])
    report = repair_bag(bag)
    assert report.files[0].backup == path.with_name(path.name + ".orig.1")
    assert hashlib.sha256(backup.read_bytes()).hexdigest() == original


@pytest.mark.parametrize("verify", [False, True])
def test_info_exits_2_on_a_bag_with_no_readable_message(corrupt_bag, tmp_path, verify):
    torn = tmp_path / "torn"
    write_torn_bag(torn)
    for bag in (corrupt_bag, torn):
        proc = _cli("info", *(["--verify"] if verify else []), str(bag))
        assert proc.returncode == 2, (bag, proc.stdout)
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and "no readable message" in lines[0] and str(bag) in lines[0]
