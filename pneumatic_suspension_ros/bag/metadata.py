"""metadata.yaml, the rosbag2 bag catalogue (written as version 9, read 1-9).

Field names, nesting and order follow rosbag2_storage's YAML encoder for
Jazzy, so `ros2 bag info` and `ros2 bag play` accept what we write. The same
mapping (without the `rosbag2_bagfile_information` wrapper) is stored inside
the MCAP file as the "rosbag2" metadata record, as rosbag2's MCAP plugin does;
its reader needs it to know that channel QoS strings use the v9 names.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from .errors import BagFormatError
from .qos import QosProfile, parse_qos, qos_to_list

METADATA_FILENAME = "metadata.yaml"
VERSION = 9


@dataclass
class TopicMetadata:
    """One topic: what `ros2 bag info` lists and what the player re-creates."""

    name: str
    type: str
    serialization_format: str = "cdr"
    offered_qos_profiles: list[QosProfile] = field(default_factory=list)
    type_description_hash: str = ""


@dataclass
class FileInformation:
    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


@dataclass
class BagMetadata:
    """The catalogue of one bag directory."""

    storage_identifier: str = "mcap"
    relative_file_paths: list[str] = field(default_factory=list)
    starting_time_ns: int = 0
    duration_ns: int = 0
    message_count: int = 0
    topics: list[TopicMetadata] = field(default_factory=list)
    topic_message_counts: dict[str, int] = field(default_factory=dict)
    files: list[FileInformation] = field(default_factory=list)
    compression_format: str = ""
    compression_mode: str = ""
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = field(default_factory=lambda: os.environ.get("ROS_DISTRO") or "jazzy")
    version: int = VERSION

    def to_mapping(self) -> dict[str, Any]:
        """The BagMetadata node as rosbag2 encodes it (key order included)."""
        return {
            "version": VERSION,
            "storage_identifier": self.storage_identifier,
            "duration": {"nanoseconds": int(self.duration_ns)},
            "starting_time": {"nanoseconds_since_epoch": int(self.starting_time_ns)},
            "message_count": int(self.message_count),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.type,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": qos_to_list(t.offered_qos_profiles),
                        "type_description_hash": t.type_description_hash,
                    },
                    "message_count": int(self.topic_message_counts.get(t.name, 0)),
                }
                for t in self.topics
            ],
            "compression_format": self.compression_format,
            "compression_mode": self.compression_mode,
            "relative_file_paths": list(self.relative_file_paths),
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": int(f.starting_time_ns)},
                    "duration": {"nanoseconds": int(f.duration_ns)},
                    "message_count": int(f.message_count),
                }
                for f in self.files
            ],
            "custom_data": dict(self.custom_data) or None,
            "ros_distro": self.ros_distro,
        }

    @classmethod
    def from_mapping(cls, info: dict[str, Any], where: str | Path = "<metadata>") -> BagMetadata:
        """Parse any rosbag2 metadata version up to 9."""
        try:
            version = int(info["version"])
            if version > VERSION:
                raise BagFormatError(where, f"metadata version {version} is newer than "
                                            f"the supported {VERSION}")
            topics: list[TopicMetadata] = []
            counts: dict[str, int] = {}
            for entry in info.get("topics_with_message_count") or []:
                tm = entry["topic_metadata"]
                topic = TopicMetadata(
                    name=str(tm["name"]),
                    type=str(tm["type"]),
                    serialization_format=str(tm.get("serialization_format", "cdr")),
                    offered_qos_profiles=parse_qos(tm.get("offered_qos_profiles")),
                    type_description_hash=str(tm.get("type_description_hash") or ""),
                )
                topics.append(topic)
                counts[topic.name] = int(entry.get("message_count", 0))
            files = [
                FileInformation(
                    path=str(f["path"]),
                    starting_time_ns=int(f["starting_time"]["nanoseconds_since_epoch"]),
                    duration_ns=int(f["duration"]["nanoseconds"]),
                    message_count=int(f["message_count"]),
                )
                for f in info.get("files") or []
            ]
            return cls(
                storage_identifier=str(info.get("storage_identifier", "")),
                relative_file_paths=[str(p) for p in info.get("relative_file_paths") or []],
                starting_time_ns=int(info["starting_time"]["nanoseconds_since_epoch"]),
                duration_ns=int(info["duration"]["nanoseconds"]),
                message_count=int(info["message_count"]),
                topics=topics,
                topic_message_counts=counts,
                files=files,
                compression_format=str(info.get("compression_format") or ""),
                compression_mode=str(info.get("compression_mode") or ""),
                custom_data={str(k): str(v) for k, v in (info.get("custom_data") or {}).items()},
                ros_distro=str(info.get("ros_distro") or ""),
                version=version,
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise BagFormatError(where, f"malformed rosbag2 metadata ({exc!r})") from None

    def dump(self) -> str:
        """metadata.yaml text."""
        return _dump({"rosbag2_bagfile_information": self.to_mapping()})

    def dump_inner(self) -> str:
        """The serialized_metadata string of the MCAP "rosbag2" metadata record."""
        return _dump(self.to_mapping())


class _Dumper(yaml.SafeDumper):
    """Indent block sequences under their key, as yaml-cpp does (cosmetic)."""

    def increase_indent(self, flow: bool = False, indentless: bool = False) -> None:
        super().increase_indent(flow, False)


def _dump(data: dict[str, Any]) -> str:
    return yaml.dump(data, Dumper=_Dumper, sort_keys=False, default_flow_style=False,
                     allow_unicode=True)


def write_metadata(bag_dir: str | Path, metadata: BagMetadata) -> Path:
    """Write metadata.yaml atomically (temp file + rename): never half a catalogue."""
    path = Path(bag_dir) / METADATA_FILENAME
    tmp = path.with_suffix(".yaml.tmp")
    tmp.write_text(metadata.dump(), encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_metadata(bag_dir: str | Path) -> BagMetadata:
    path = Path(bag_dir) / METADATA_FILENAME
    try:
        doc = yaml.safe_load(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise BagFormatError(path, "no metadata.yaml (a crashed recording? try "
                                   "`pneumatic-suspension bag-recover`)") from None
    except yaml.YAMLError as exc:
        raise BagFormatError(path, f"not valid YAML ({exc})") from None
    if not isinstance(doc, dict) or "rosbag2_bagfile_information" not in doc:
        raise BagFormatError(path, "no rosbag2_bagfile_information section")
    return BagMetadata.from_mapping(doc["rosbag2_bagfile_information"], path)
