"""CDR -> Python objects without rclpy, using rosbags' pure-Python type system.

The type store starts with rosbags' Jazzy core types and learns any other type
from the definitions stored in the bag itself, so a report can be made on a
machine with no ROS installation.
"""

from __future__ import annotations

from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from .reader import BagReader


class Decoder:
    """Deserialize messages of one or more bags."""

    def __init__(self, readers: BagReader | list[BagReader] | None = None) -> None:
        self.store: Typestore = get_typestore(Stores.ROS2_JAZZY)
        self.unknown: dict[str, str] = {}  # type -> why its definition could not be used
        for reader in [readers] if isinstance(readers, BagReader) else readers or []:
            self.learn(reader)

    def learn(self, reader: BagReader) -> None:
        """Register types the store does not know yet from the bag's schemas."""
        for name, schema in reader.schemas.items():
            if name in self.store.fielddefs or schema.encoding != "ros2msg" or not schema.data:
                continue
            try:
                self.store.register(get_types_from_msg(schema.data.decode("utf-8"), name))
            except Exception as exc:  # noqa: BLE001 - an unparsable definition loses that type
                self.unknown[name] = str(exc)

    def decode(self, data: bytes | memoryview, msgtype: str) -> Any:
        return self.store.deserialize_cdr(data, msgtype)

    def encode(self, message: Any, msgtype: str) -> bytes:
        return bytes(self.store.serialize_cdr(message, msgtype))
