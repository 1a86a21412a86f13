"""Write a rosbag2 bag directory: metadata.yaml (v9) plus one chunked MCAP file.

Why the `mcap` library and not rosbags' Writer: rosbags (0.11) keeps every
chunk index in memory and writes no channel `topic_type_hash`, no publish
time and no "rosbag2" metadata record, and it cannot be told to flush a chunk
on demand. With `mcap.writer.Writer` we control when a chunk reaches the
file, so a recorder killed with SIGKILL loses at most the chunk in progress
(bounded by `chunk_size` bytes and `flush_period` seconds), and the file
carries exactly what rosbag2's MCAP plugin writes:

* profile "ros2", one schema per type (encoding "ros2msg", the full
  concatenated definition), one channel per topic (encoding "cdr", metadata
  `offered_qos_profiles` = YAML string, `topic_type_hash` = RIHS01 string);
* a "rosbag2" metadata record with `serialized_metadata` (the v9 catalogue),
  written on open and again on close like rosbag2 does; rosbag2's reader
  uses it to parse the QoS strings, bag-recover to keep custom_data;
* chunks uncompressed by default (rosbag2's default), with message indexes,
  and a summary section (statistics, chunk indexes, repeated schemas/channels).
"""

from __future__ import annotations

import os
import time
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import BinaryIO, Self

from mcap.writer import CompressionType, Writer

from .errors import BagError, BagExistsError
from .metadata import BagMetadata, FileInformation, TopicMetadata, write_metadata
from .msgdef import message_definition, type_hash
from .qos import QosProfile, dump_qos_string

DEFAULT_CHUNK_SIZE = 1024 * 1024
DEFAULT_FLUSH_PERIOD = 1.0
_NEVER = 1 << 62  # chunk size handed to mcap so only we decide when a chunk closes
# Message record overhead inside a chunk: opcode(1) + length(8) + channel(2) +
# sequence(4) + log_time(8) + publish_time(8); used to estimate the chunk size.
_RECORD_OVERHEAD = 31

try:
    from importlib.metadata import version as _pkg_version

    _LIBRARY = f"pneumatic_suspension_ros/{_pkg_version('pneumatic_suspension_ros')}"
except Exception:  # noqa: BLE001 - not installed (source tree): still a useful id
    _LIBRARY = "pneumatic_suspension_ros"


@dataclass
class TopicStats:
    """Per-topic running numbers (for diagnostics and metadata)."""

    channel_id: int
    metadata: TopicMetadata
    count: int = 0
    bytes: int = 0
    first_log_time: int | None = None
    last_log_time: int | None = None


class BagWriter:
    """One rosbag2 MCAP bag directory, written incrementally.

    Use as a context manager, or call open() ... close(). close() writes the
    summary, the "rosbag2" record and metadata.yaml; abort() leaves whatever
    chunks are already on disk for `bag-recover`.
    """

    def __init__(self, path: str | Path, *, chunk_size: int = DEFAULT_CHUNK_SIZE,
                 flush_period: float = DEFAULT_FLUSH_PERIOD, compression: str = "none",
                 custom_data: dict[str, str] | None = None, ros_distro: str | None = None,
                 fsync: bool = False) -> None:
        self.path = Path(path)
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        if flush_period <= 0:
            raise ValueError(f"flush_period must be positive, got {flush_period}")
        try:
            self._compression = {"none": CompressionType.NONE, "": CompressionType.NONE,
                                 "zstd": CompressionType.ZSTD,
                                 "lz4": CompressionType.LZ4}[compression.lower()]
        except KeyError:
            raise ValueError(f"unknown chunk compression {compression!r} "
                             "(none, zstd, lz4)") from None
        self.chunk_size = int(chunk_size)
        self.flush_period = float(flush_period)
        self.fsync = fsync
        self.metadata = BagMetadata(custom_data=dict(custom_data or {}))
        if ros_distro:
            self.metadata.ros_distro = ros_distro
        self.file_name = f"{self.path.name}_0.mcap"
        self.topics: dict[str, TopicStats] = {}
        self.message_count = 0
        self.bytes_written = 0
        self.chunks_flushed = 0
        self._schemas: dict[str, int] = {}
        self._stream: BinaryIO | None = None
        self._mcap: Writer | None = None
        self._pending_bytes = 0
        self._pending_since: float | None = None
        self._min_log = 0
        self._max_log = 0
        self.closed = False

    # -- lifecycle ---------------------------------------------------------------
    def open(self) -> Self:
        if self.path.exists():
            raise BagExistsError(self.path)
        try:
            self.path.mkdir(parents=True)
        except FileExistsError:
            raise BagExistsError(self.path) from None
        except OSError as exc:
            raise BagError(self.path, f"cannot create bag directory ({exc.strerror})") from None
        self._stream = (self.path / self.file_name).open("xb")
        self._mcap = Writer(self._stream, chunk_size=_NEVER, compression=self._compression)
        self._mcap.start(profile="ros2", library=_LIBRARY)
        # rosbag2 writes this record on open and again on close: a crashed file then
        # still says "metadata v9" (how its QoS strings read) and keeps custom_data
        self._mcap.add_metadata("rosbag2",
                                {"serialized_metadata": self._final_metadata().dump_inner()})
        self._sync()
        return self

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        if self._mcap is not None:
            if exc_type is None or issubclass(exc_type, KeyboardInterrupt):
                self.close()
            else:
                self.abort()

    # -- topics and messages -------------------------------------------------------
    def add_topic(self, name: str, msgtype: str, *,
                  offered_qos_profiles: Iterable[QosProfile] = (),
                  type_description_hash: str | None = None,
                  serialization_format: str = "cdr",
                  definition: tuple[str, str] | None = None) -> int:
        """Register a topic (idempotent per name); returns its MCAP channel id.

        type_description_hash: the publishers' RIHS01 hash if known; computed
        with rosbags for known types otherwise, "" when neither is possible.
        """
        mcap = self._require_open()
        existing = self.topics.get(name)
        if existing is not None:
            if existing.metadata.type != msgtype:
                raise BagError(self.path, f"topic {name} already recorded as "
                                          f"{existing.metadata.type}, not {msgtype}")
            return existing.channel_id
        if msgtype not in self._schemas:
            encoding, text = definition or message_definition(msgtype)
            self._schemas[msgtype] = mcap.register_schema(
                name=msgtype, encoding=encoding, data=text.encode("utf-8"))
        qos = list(offered_qos_profiles)
        digest = type_description_hash if type_description_hash else type_hash(msgtype)
        meta = TopicMetadata(name=name, type=msgtype, serialization_format=serialization_format,
                             offered_qos_profiles=qos, type_description_hash=digest)
        channel_id = mcap.register_channel(
            topic=name, message_encoding=serialization_format,
            schema_id=self._schemas[msgtype],
            metadata={"offered_qos_profiles": dump_qos_string(qos),
                      "topic_type_hash": digest})
        self.topics[name] = TopicStats(channel_id=channel_id, metadata=meta)
        self.metadata.topics.append(meta)
        return channel_id

    def write(self, topic: str, data: bytes | memoryview, log_time: int,
              publish_time: int | None = None, sequence: int = 0) -> None:
        """Append one serialized message; log_time = receive time [ns since epoch]."""
        mcap = self._require_open()
        stats = self.topics.get(topic)
        if stats is None:
            raise BagError(self.path, f"topic {topic} was not added before writing")
        payload = bytes(data)
        mcap.add_message(channel_id=stats.channel_id, log_time=int(log_time), data=payload,
                         publish_time=int(log_time if publish_time is None else publish_time),
                         sequence=int(sequence) & 0xFFFFFFFF)
        size = len(payload)
        stats.count += 1
        stats.bytes += size
        if stats.first_log_time is None:
            stats.first_log_time = log_time
        stats.last_log_time = log_time
        if self.message_count == 0:
            self._min_log = self._max_log = log_time
        else:
            self._min_log = min(self._min_log, log_time)
            self._max_log = max(self._max_log, log_time)
        self.message_count += 1
        self.bytes_written += size
        self._pending_bytes += size + _RECORD_OVERHEAD
        if self._pending_since is None:
            self._pending_since = time.monotonic()
        if self._pending_bytes >= self.chunk_size:
            self.flush()

    def maybe_flush(self, now: float | None = None) -> bool:
        """Close the chunk in progress if it is older than flush_period; call often."""
        if self._pending_since is None:
            return False
        now = time.monotonic() if now is None else now
        if now - self._pending_since >= self.flush_period:
            self.flush()
            return True
        return False

    def flush(self) -> None:
        """Finish the chunk in progress and push it to the OS (survives SIGKILL)."""
        mcap = self._require_open()
        if self._pending_since is None and self._pending_bytes == 0:
            return
        mcap.flush()
        self._sync()
        self._pending_bytes = 0
        self._pending_since = None
        self.chunks_flushed += 1

    def close(self) -> BagMetadata:
        """Finish the MCAP (summary, footer) and write metadata.yaml; idempotent."""
        if self._mcap is None:
            return self.metadata
        meta = self._final_metadata()
        self._mcap.add_metadata("rosbag2", {"serialized_metadata": meta.dump_inner()})
        self._mcap.finish()
        self._close_stream()
        write_metadata(self.path, meta)
        self.closed = True
        return meta

    def abort(self) -> None:
        """Stop without summary or metadata.yaml (what a crash leaves, but tidy)."""
        if self._mcap is None:
            return
        try:
            self._mcap.flush()
        finally:
            self._close_stream()

    # -- helpers -----------------------------------------------------------------
    def _final_metadata(self) -> BagMetadata:
        meta = self.metadata
        start = self._min_log if self.message_count else 0
        duration = self._max_log - self._min_log if self.message_count else 0
        meta.relative_file_paths = [self.file_name]
        meta.starting_time_ns = start
        meta.duration_ns = duration
        meta.message_count = self.message_count
        meta.topic_message_counts = {name: s.count for name, s in self.topics.items()}
        meta.files = [FileInformation(self.file_name, start, duration, self.message_count)]
        return meta

    def _require_open(self) -> Writer:
        if self._mcap is None:
            raise BagError(self.path, "bag is not open for writing")
        return self._mcap

    def _sync(self) -> None:
        assert self._stream is not None
        self._stream.flush()
        if self.fsync:
            os.fsync(self._stream.fileno())

    def _close_stream(self) -> None:
        stream, self._stream, self._mcap = self._stream, None, None
        if stream is not None:
            stream.flush()
            if self.fsync:
                os.fsync(stream.fileno())
            stream.close()
