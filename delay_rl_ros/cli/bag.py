"""``delay-rl bag``: inspect and repair bags (``info``, ``repair``).

``delay-rl bag info BAG`` prints what ``ros2 bag info`` prints (files, size, storage, duration,
start/end, message count, topics with type, count and serialization) plus whether the MCAP index
is present; ``--json`` prints the same as JSON, ``--verify`` also reads every message (checks
each chunk's CRC and decompression). ``delay-rl bag repair BAG`` rewrites a crashed or cut MCAP
bag with its index and (re)writes ``metadata.yaml``, keeping the originals as ``.orig``; it
refuses (exit 2) when it would keep fewer messages than it drops, unless ``--force``. BAG is a
bag folder or a ``.mcap``/``.db3`` file. Bad input (missing, empty, not MCAP, corrupt, no
readable message) ends in one line and exit code 2.
"""

from __future__ import annotations

import datetime as _dt
import json
import sys

from delay_rl_ros.bag import BagError, open_bag, repair_bag
from delay_rl_ros.cli.main import add_command


def register(subparsers) -> None:
    p = add_command(
        subparsers, "bag", "inspect (info) and repair bags",
        "Inspect and repair bags (rosbag2 folders, .mcap or .db3 files).\n\n"
        "  info BAG    what `ros2 bag info` shows, plus whether the MCAP index is\n"
        "              present (--json, --verify reads every message)\n"
        "  repair BAG  rewrite a crashed/cut MCAP bag with its index and\n"
        "              (re)write metadata.yaml; the originals are kept as\n"
        "              .orig; refuses (exit 2) to keep less than it drops\n"
        "              unless --force\n\n"
        "Bad input (missing, empty, not MCAP, corrupt) ends in one line, exit 2.")
    sub = p.add_subparsers(dest="bag_command", metavar="ACTION", required=True)
    info = sub.add_parser("info", help="summary of a bag (like `ros2 bag info`)",
                          description="Summary of a bag folder or .mcap/.db3 file.")
    info.add_argument("bag", metavar="BAG", help="bag folder or storage file")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument("--verify", action="store_true",
                      help="read every message (checks chunk CRCs and decompression)")
    info.set_defaults(func=run)
    rep = sub.add_parser("repair", help="add the missing index to a crashed/cut MCAP bag",
                         description="Rewrite a truncated or unindexed MCAP bag with summary "
                                     "and index (all valid messages kept) and (re)write "
                                     "metadata.yaml.")
    rep.add_argument("bag", metavar="BAG", help="bag folder or .mcap file")
    rep.add_argument("--force", action="store_true",
                     help="repair even when a file would keep fewer messages than it drops "
                          "(the original is kept as .orig either way)")
    rep.set_defaults(func=run)


def _stamp(ns: int | None) -> str:
    if ns is None:
        return "-"
    t = _dt.datetime.fromtimestamp(ns / 1e9)
    return f"{t:%b %d %Y %H:%M:%S}.{ns % 1_000_000_000:09d} ({ns // 1_000_000_000}." \
           f"{ns % 1_000_000_000:09d})"


def _size(n: int) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.1f} {unit}" if unit != "B" else f"{n} B"
        n /= 1024
    return f"{n} B"  # pragma: no cover


def info_dict(reader, verified: int | None = None) -> dict:
    """The facts ``bag info`` shows, as a JSON-able dict."""
    return {
        "path": str(reader.path),
        "files": [str(f) for f in reader.files],
        "size_bytes": reader.size_bytes,
        "storage_identifier": reader.storage_identifier,
        "ros_distro": reader.ros_distro,
        "duration_ns": reader.duration_ns,
        "start_ns": reader.start_time_ns,
        "end_ns": reader.end_time_ns,
        "message_count": reader.message_count,
        "indexed": reader.indexed,
        "truncated": reader.truncated,
        "topics": [{"name": t.name, "type": t.type, "count": t.message_count,
                    "serialization_format": t.serialization_format,
                    "reliability": sorted({q.get("reliability", "") for q in
                                           t.offered_qos_profiles})}
                   for t in reader.topics.values()],
        "warnings": list(reader.warnings),
        "verified_messages": verified,
    }


def _print_info(d: dict) -> None:
    rows = [("Files", ("\n" + " " * 21).join(d["files"])), ("Bag size", _size(d["size_bytes"])),
            ("Storage id", d["storage_identifier"]), ("ROS Distro", d["ros_distro"] or "-"),
            ("Duration", f"{d['duration_ns'] / 1e9:.9f}s"), ("Start", _stamp(d["start_ns"])),
            ("End", _stamp(d["end_ns"])), ("Messages", str(d["message_count"]))]
    for key, value in rows:
        print(f"{key + ':':<20} {value}")
    topics = d["topics"]
    if not topics:
        print(f"{'Topic information:':<20} (none)")
    for i, t in enumerate(topics):
        label = "Topic information:" if i == 0 else ""
        print(f"{label:<20} Topic: {t['name']} | Type: {t['type']} | Count: {t['count']} | "
              f"Serialization Format: {t['serialization_format']}")
    if d["indexed"]:
        index = "complete (summary present)"
    elif d["truncated"]:
        index = "missing, file is cut off (read as far as valid): run `delay-rl bag repair`"
    else:
        index = "missing (no summary, e.g. recorder was killed): run `delay-rl bag repair`"
    print(f"{'Index:':<20} {index}")
    if d["verified_messages"] is not None:
        print(f"{'Verified:':<20} {d['verified_messages']} messages read, all chunks valid")
    for w in d["warnings"]:
        print(f"warning: {w}", file=sys.stderr)


def run(args) -> int:
    if args.bag_command == "repair":
        report = repair_bag(args.bag, force=args.force)
        for line in report.lines():
            print(line)
        dropped = "an unknown number" if report.dropped is None else str(report.dropped)
        print(f"{report.bag}: {report.kept} messages kept, {dropped} dropped")
        return 0
    with open_bag(args.bag) as reader:
        readable = sum(t.message_count for t in reader.topics.values())
        if readable == 0:  # none, or only messages whose channel/schema was lost
            raise BagError(f"{reader.path}: no readable message in the bag"
                           + (f" ({reader.warnings[-1]})" if reader.warnings else ""))
        verified = None
        if args.verify:
            if reader.corrupt_chunks:
                raise BagError(reader.corrupt_chunks[0])
            verified = 0
            for _msg in reader.messages():
                verified += 1
            if verified == 0:
                raise BagError(f"{reader.path}: no readable message in the bag")
            if verified != reader.message_count:
                raise BagError(f"{reader.path}: index says {reader.message_count} messages, "
                               f"{verified} could be read")
        d = info_dict(reader, verified)
    if args.json:
        print(json.dumps(d, indent=2))
    else:
        _print_info(d)
    return 0
