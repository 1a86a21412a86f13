"""Read rosbag2 MCAP bags: ours, and those of `ros2 bag record -s mcap`.

A bag is a directory with metadata.yaml and one or more .mcap files (a split
recording lists several in relative_file_paths, in time order). A directory
without metadata.yaml, or a single .mcap file, is read from the MCAP summary
alone. Messages come out in log-time (receive-time) order, raw CDR bytes; see
decode.py to turn them into objects without rclpy.
"""

from __future__ import annotations

import heapq
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Schema

from .errors import BagFormatError
from .metadata import METADATA_FILENAME, BagMetadata, TopicMetadata, read_metadata
from .qos import parse_qos

MCAP_MAGIC = b"\x89MCAP0\r\n"


@dataclass(frozen=True)
class BagMessage:
    """One recorded message; times in ns since the epoch of the recording clock."""

    topic: str
    msgtype: str
    log_time: int
    publish_time: int
    data: bytes
    sequence: int = 0


@dataclass
class McapFileInfo:
    path: Path
    message_count: int
    start_ns: int
    end_ns: int
    channel_counts: dict[str, int] = field(default_factory=dict)


def _open_mcap(path: Path) -> IO[bytes]:
    try:
        return path.open("rb")
    except OSError as exc:
        raise BagFormatError(path, f"cannot open ({exc.strerror})") from None


class BagReader:
    """A read-only view of one bag (directory or .mcap file)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        if not self.path.exists():
            raise BagFormatError(self.path, "no such bag (directory or .mcap file)")
        self.metadata: BagMetadata | None = None
        if self.path.is_dir():
            if (self.path / METADATA_FILENAME).exists():
                self.metadata = read_metadata(self.path)
                if self.metadata.storage_identifier not in ("mcap", ""):
                    raise BagFormatError(self.path, "storage "
                                         f"{self.metadata.storage_identifier!r} is not MCAP "
                                         "(convert with `ros2 bag convert` or rosbags-convert)")
                if self.metadata.compression_mode == "file":
                    raise BagFormatError(self.path, "file-compressed bags are not supported; "
                                         "decompress with `ros2 bag decompress` first")
                self.files = [self.path / p for p in self.metadata.relative_file_paths]
            else:
                self.files = sorted(self.path.glob("*.mcap"))
        else:
            self.files = [self.path]
        if not self.files:
            raise BagFormatError(self.path, "contains no .mcap file")
        self.schemas: dict[str, Schema] = {}
        self.channels: dict[str, Channel] = {}
        self.file_infos: list[McapFileInfo] = [self._scan(p) for p in self.files]
        self.topics: dict[str, TopicMetadata] = self._topics()

    # -- summary -----------------------------------------------------------------
    def _scan(self, path: Path) -> McapFileInfo:
        if not path.is_file():
            raise BagFormatError(path, "listed in metadata.yaml but missing")
        with _open_mcap(path) as stream:
            if stream.read(8) != MCAP_MAGIC:
                raise BagFormatError(path, "not an MCAP file (bad magic)")
            stream.seek(0)
            try:
                summary = make_reader(stream).get_summary()
            except (McapError, ValueError, EOFError):
                summary = None
        if summary is None or summary.statistics is None:
            raise BagFormatError(path, "MCAP has no valid summary and footer (an interrupted "
                                       "recording?); run `pneumatic-suspension bag-recover` "
                                       "on the bag")
        by_id: dict[int, str] = {}
        for cid, ch in summary.channels.items():
            by_id[cid] = ch.topic
            self.channels.setdefault(ch.topic, ch)
            schema = summary.schemas.get(ch.schema_id)
            if schema is not None:
                self.schemas.setdefault(schema.name, schema)
        stats = summary.statistics
        counts: dict[str, int] = {}
        for cid, n in stats.channel_message_counts.items():
            counts[by_id.get(cid, str(cid))] = counts.get(by_id.get(cid, str(cid)), 0) + n
        return McapFileInfo(path, stats.message_count, stats.message_start_time,
                            stats.message_end_time, counts)

    def _topics(self) -> dict[str, TopicMetadata]:
        if self.metadata is not None and self.metadata.topics:
            return {t.name: t for t in self.metadata.topics}
        out: dict[str, TopicMetadata] = {}
        for name, ch in self.channels.items():
            schema_name = next((s.name for s in self.schemas.values()
                                if s.id == ch.schema_id), "")
            out[name] = TopicMetadata(
                name=name, type=schema_name, serialization_format=ch.message_encoding,
                offered_qos_profiles=parse_qos(ch.metadata.get("offered_qos_profiles")),
                type_description_hash=ch.metadata.get("topic_type_hash", ""))
        return out

    @property
    def message_count(self) -> int:
        return sum(f.message_count for f in self.file_infos)

    def topic_counts(self) -> dict[str, int]:
        counts: dict[str, int] = dict.fromkeys(self.topics, 0)
        for info in self.file_infos:
            for topic, n in info.channel_counts.items():
                counts[topic] = counts.get(topic, 0) + n
        return counts

    @property
    def start_ns(self) -> int:
        starts = [f.start_ns for f in self.file_infos if f.message_count]
        return min(starts) if starts else 0

    @property
    def end_ns(self) -> int:
        ends = [f.end_ns for f in self.file_infos if f.message_count]
        return max(ends) if ends else 0

    def definition(self, msgtype: str) -> tuple[str, str]:
        """(encoding, text) of a type's schema as stored in the bag."""
        schema = self.schemas.get(msgtype)
        if schema is None:
            return "", ""
        return schema.encoding, schema.data.decode("utf-8", errors="replace")

    # -- messages ----------------------------------------------------------------
    def messages(self, topics: Iterable[str] | None = None, start_ns: int | None = None,
                 stop_ns: int | None = None) -> Iterator[BagMessage]:
        """Messages in log-time order over all files; start inclusive, stop exclusive."""
        wanted = None if topics is None else list(dict.fromkeys(topics))
        iters = [self._file_messages(p, wanted, start_ns, stop_ns) for p in self.files]
        if len(iters) == 1:
            yield from iters[0]
        else:
            yield from heapq.merge(*iters, key=lambda m: m.log_time)

    def _file_messages(self, path: Path, topics: list[str] | None, start_ns: int | None,
                       stop_ns: int | None) -> Iterator[BagMessage]:
        with _open_mcap(path) as stream:
            reader = make_reader(stream)
            try:
                for schema, channel, msg in reader.iter_messages(
                        topics=topics, starting_at=start_ns, ending_before=stop_ns,
                        log_time_order=True):
                    yield BagMessage(topic=channel.topic,
                                     msgtype=schema.name if schema is not None else "",
                                     log_time=msg.log_time, publish_time=msg.publish_time,
                                     data=msg.data, sequence=msg.sequence)
            except (McapError, EOFError) as exc:
                raise BagFormatError(path, f"damaged MCAP data ({exc})") from None
