"""Recover a bag whose recorder died (SIGKILL, power loss, full disk).

Such a bag has an MCAP file without summary and footer, possibly ending in half
a chunk, and no metadata.yaml. We read it front to back with the mcap
library's non-seeking StreamReader, keep every record up to the last complete,
CRC-valid chunk, and write a complete indexed MCAP in its place. The original
is kept beside it as `<name>.mcap.orig`, so recovery never loses data; the new
metadata.yaml carries the true counts. This is what `ros2 bag reindex` does
for an MCAP bag on a Jazzy machine, plus the repair of the truncated tail.

    python -m pneumatic_suspension_ros.bag.recover BAG_DIR
    pneumatic-suspension bag-recover BAG_DIR
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Footer, Message, Metadata, Schema
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer

from .errors import BagError, BagFormatError
from .metadata import (
    METADATA_FILENAME,
    BagMetadata,
    FileInformation,
    TopicMetadata,
    read_metadata,
    write_metadata,
)
from .qos import parse_qos
from .reader import MCAP_MAGIC

ORIG_SUFFIX = ".orig"


@dataclass
class FileRecovery:
    """What recovery found in one MCAP file."""

    path: Path
    was_complete: bool
    messages: int = 0
    topic_counts: dict[str, int] = field(default_factory=dict)
    start_ns: int = 0
    end_ns: int = 0
    bytes_kept: int = 0
    bytes_discarded: int = 0
    stop_reason: str = ""
    original: Path | None = None


@dataclass
class RecoveryResult:
    bag: Path
    files: list[FileRecovery]
    metadata: BagMetadata

    @property
    def messages(self) -> int:
        return sum(f.messages for f in self.files)

    def describe(self) -> str:
        lines = [f"bag {self.bag}: {self.messages} messages"]
        for f in self.files:
            state = "complete" if f.was_complete else (
                f"truncated, rewritten (original kept as {f.original.name})"
                if f.original else "truncated")
            lines.append(f"  {f.path.name}: {state}; {f.messages} messages, "
                         f"{f.bytes_discarded} trailing bytes unusable"
                         + (f" ({f.stop_reason})" if f.stop_reason else ""))
            for topic, n in sorted(f.topic_counts.items()):
                lines.append(f"    {topic}: {n}")
        return "\n".join(lines)


@dataclass
class _Salvage:
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    metadata: list[Metadata] = field(default_factory=list)
    profile: str = "ros2"
    library: str = ""
    good_end: int = 0
    complete: bool = False
    stop_reason: str = ""
    counts: dict[int, int] | None = None  # from the summary of a complete file
    start_ns: int = 0
    end_ns: int = 0

    def channel_counts(self) -> dict[int, int]:
        if self.counts is not None:
            return dict(self.counts)
        out: dict[int, int] = {}
        for msg in self.messages:
            out[msg.channel_id] = out.get(msg.channel_id, 0) + 1
        return out

    def time_range(self) -> tuple[int, int]:
        if self.counts is not None:
            return self.start_ns, self.end_ns
        times = [m.log_time for m in self.messages if m.channel_id in self.channels]
        return min(times, default=0), max(times, default=0)


def _salvage(path: Path) -> _Salvage:
    """Every record up to the last whole one; chunks only if complete and CRC-valid."""
    out = _Salvage()
    size = path.stat().st_size
    with path.open("rb") as f:
        reader = StreamReader(f, emit_chunks=True, validate_crcs=False,
                              record_size_limit=max(size, 1))
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                break
            except Exception as exc:  # noqa: BLE001 - past the last good record is garbage
                out.stop_reason = f"{type(exc).__name__}: {exc}" if str(exc) else \
                    type(exc).__name__
                break
            if isinstance(record, Chunk):
                try:
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # noqa: BLE001 - CRC, decompression or parse error
                    out.stop_reason = f"damaged chunk: {type(exc).__name__}: {exc}"
                    break
                for rec in inner:
                    _keep(out, rec)
            else:
                _keep(out, record)
                if hasattr(record, "profile"):
                    out.profile = getattr(record, "profile", "ros2") or "ros2"
                    out.library = getattr(record, "library", "")
            out.good_end = f.tell()
            if isinstance(record, Footer):
                out.complete = True
                break
    if not out.stop_reason and not out.complete:
        out.stop_reason = "no footer"
    return out


def _keep(out: _Salvage, rec: object) -> None:
    if isinstance(rec, Schema):
        out.schemas.setdefault(rec.id, rec)
    elif isinstance(rec, Channel):
        out.channels.setdefault(rec.id, rec)
    elif isinstance(rec, Message):
        out.messages.append(rec)
    elif isinstance(rec, Metadata):
        out.metadata.append(rec)


def _from_summary(path: Path) -> _Salvage | None:
    """Schemas, channels and counts of a complete file, without reading its messages."""
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            records = list(reader.iter_metadata())
    except (McapError, EOFError, ValueError, OSError):
        return None
    stats = summary.statistics
    out = _Salvage(schemas=dict(summary.schemas), channels=dict(summary.channels),
                   complete=True, good_end=path.stat().st_size)
    out.metadata = records
    out.counts = dict(stats.channel_message_counts)
    out.start_ns, out.end_ns = stats.message_start_time, stats.message_end_time
    return out


def _rewrite(path: Path, salvage: _Salvage, meta_text: str | None) -> Path:
    """Move the original aside and write a complete MCAP with the salvaged records."""
    original = path.with_name(path.name + ORIG_SUFFIX)
    if original.exists():
        raise BagError(original, "exists already from an earlier recovery; move it away "
                                 "first (it may be the only copy of the recorded data)")
    os.replace(path, original)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("xb") as stream:
            writer = Writer(stream, compression=CompressionType.NONE)
            writer.start(profile=salvage.profile, library=salvage.library or
                         "pneumatic_suspension_ros bag-recover")
            schema_ids: dict[int, int] = {}
            for sid, schema in sorted(salvage.schemas.items()):
                schema_ids[sid] = writer.register_schema(schema.name, schema.encoding,
                                                         schema.data)
            channel_ids: dict[int, int] = {}
            for cid, ch in sorted(salvage.channels.items()):
                channel_ids[cid] = writer.register_channel(
                    ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0),
                    dict(ch.metadata))
            for msg in salvage.messages:
                if msg.channel_id not in channel_ids:
                    continue
                writer.add_message(channel_ids[msg.channel_id], msg.log_time, msg.data,
                                   msg.publish_time, msg.sequence)
            for md in salvage.metadata:
                if md.name != "rosbag2":
                    writer.add_metadata(md.name, dict(md.metadata))
            if meta_text is not None:
                writer.add_metadata("rosbag2", {"serialized_metadata": meta_text})
            writer.finish()
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        # put the data back where it was rather than leave the bag without its file
        if tmp.exists():
            tmp.unlink()
        os.replace(original, path)
        raise
    return original


def _topics_from(salvage: _Salvage) -> list[TopicMetadata]:
    topics = []
    for _cid, ch in sorted(salvage.channels.items()):
        schema = salvage.schemas.get(ch.schema_id)
        topics.append(TopicMetadata(
            name=ch.topic, type=schema.name if schema else "",
            serialization_format=ch.message_encoding,
            offered_qos_profiles=parse_qos(ch.metadata.get("offered_qos_profiles")),
            type_description_hash=ch.metadata.get("topic_type_hash", "")))
    return topics


def _embedded_metadata(salvages: list[tuple[Path, _Salvage, bool]]) -> BagMetadata | None:
    """The last parsable "rosbag2" metadata record of the files, if any."""
    found = None
    for path, salvage, _ in salvages:
        for record in salvage.metadata:
            text = record.metadata.get("serialized_metadata") if record.name == "rosbag2" \
                else None
            if not text:
                continue
            try:
                found = BagMetadata.from_mapping(yaml.safe_load(text), path)
            except (BagFormatError, yaml.YAMLError, AttributeError):
                continue
    return found


def _mcap_files(bag: Path, old: BagMetadata | None) -> list[Path]:
    if old is not None and old.relative_file_paths:
        files = [bag / p for p in old.relative_file_paths]
        if all(p.is_file() for p in files):
            return files
    return sorted(p for p in bag.glob("*.mcap") if p.is_file())


def recover_bag(bag_dir: str | Path) -> RecoveryResult:
    """Make `bag_dir` a complete, indexed bag with a true metadata.yaml.

    Complete MCAP files are left as they are (only metadata.yaml is rebuilt);
    truncated ones are rewritten, the original kept as <file>.orig.
    """
    bag = Path(bag_dir)
    if not bag.exists():
        raise BagFormatError(bag, "no such bag directory")
    if bag.is_file():
        raise BagFormatError(bag, "is a file; give the bag directory that contains it")
    old: BagMetadata | None = None
    if (bag / METADATA_FILENAME).exists():
        try:
            old = read_metadata(bag)
        except BagFormatError:
            old = None  # a damaged catalogue is what we are here to replace
    files = _mcap_files(bag, old)
    if not files:
        raise BagFormatError(bag, "contains no .mcap file to recover")

    meta = BagMetadata()
    results: list[FileRecovery] = []
    salvages: list[tuple[Path, _Salvage, bool]] = []
    for path in files:
        try:
            with path.open("rb") as f:
                magic = f.read(8)
        except OSError as exc:
            raise BagFormatError(path, f"cannot read ({exc.strerror})") from None
        if magic != MCAP_MAGIC:
            raise BagFormatError(path, "not an MCAP file (bad magic)")
        summary = _from_summary(path)
        salvages.append((path, summary or _salvage(path), summary is not None))

    if old is not None:
        meta.custom_data = dict(old.custom_data)
        meta.ros_distro = old.ros_distro or meta.ros_distro
    else:  # no catalogue: the "rosbag2" record written when the file was opened
        embedded = _embedded_metadata(salvages)
        if embedded is not None:
            meta.custom_data = dict(embedded.custom_data)
            meta.ros_distro = embedded.ros_distro or meta.ros_distro
    topics: dict[str, TopicMetadata] = {}
    counts: dict[str, int] = {}
    for path, salvage, complete in salvages:
        for t in _topics_from(salvage):
            topics.setdefault(t.name, t)
        by_id = {cid: ch.topic for cid, ch in salvage.channels.items()}
        per_topic: dict[str, int] = dict.fromkeys(by_id.values(), 0)
        for cid, n in salvage.channel_counts().items():
            if cid in by_id:
                per_topic[by_id[cid]] += n
        start, end = salvage.time_range()
        rec = FileRecovery(path=path, was_complete=complete,
                           messages=sum(per_topic.values()), topic_counts=per_topic,
                           start_ns=start, end_ns=end,
                           bytes_kept=salvage.good_end,
                           bytes_discarded=max(0, path.stat().st_size - salvage.good_end),
                           stop_reason="" if complete else salvage.stop_reason)
        results.append(rec)
        for topic, n in per_topic.items():
            counts[topic] = counts.get(topic, 0) + n

    meta.topics = list(topics.values())
    meta.topic_message_counts = counts
    meta.relative_file_paths = [p.name for p in files]
    meta.files = [FileInformation(r.path.name, r.start_ns, r.end_ns - r.start_ns, r.messages)
                  for r in results]
    meta.message_count = sum(r.messages for r in results)
    starts = [r.start_ns for r in results if r.messages]
    ends = [r.end_ns for r in results if r.messages]
    meta.starting_time_ns = min(starts, default=0)
    meta.duration_ns = (max(ends) - meta.starting_time_ns) if ends else 0

    for (path, salvage, complete), rec in zip(salvages, results):
        if not complete:
            rec.original = _rewrite(path, salvage, meta.dump_inner())
    write_metadata(bag, meta)
    return RecoveryResult(bag=bag, files=results, metadata=meta)


def main(argv: Sequence[str] | None = None) -> int:
    """`bag-recover BAG_DIR...`: exit 0 when every bag is readable afterwards."""
    parser = argparse.ArgumentParser(
        prog="pneumatic-suspension bag-recover",
        description="Repair rosbag2 MCAP bags left by a killed recorder (keeps the "
                    "original MCAP as .mcap.orig) and rewrite metadata.yaml with true counts.")
    parser.add_argument("bags", nargs="+", type=Path, help="bag directories")
    args = parser.parse_args(list(sys.argv[1:] if argv is None else argv))
    status = 0
    for bag in args.bags:
        try:
            result = recover_bag(bag)
        except BagError as exc:
            print(f"error: {exc}", file=sys.stderr)
            status = 2
            continue
        print(result.describe())
    return status


if __name__ == "__main__":
    sys.exit(main())
