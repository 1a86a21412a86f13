"""Take a message together with its publisher's GID (rmw_message_info_t.publisher_gid).

Why this module: the plant must tell its commander's valve commands from a
second publisher's (loop/commander.py), and the GID of the sending publisher
is the identity DDS gives each message. Jazzy's rclpy does not expose it:
`take_message` returns source/received timestamps and sequence numbers only
(`publisher_gid` was added to rclpy's MessageInfo in rolling, ros2/rclpy#1466,
June 2025). So the message is taken serialized with `rcl_take_serialized_message` through ctypes (which
fills the whole rmw_message_info_t) and deserialized by rclpy, or, for a
subscription created with raw=True (the plant's valve_voltage), handed over
as the CDR bytes for pneumatic_suspension_ros.wire to decode.

Cost, measured (800 JointState messages taken in a row, 3 rounds, this
2-core machine at load 8.6-10 from other work): rclpy's take_message 18-57
µs a message, this take 38-54 µs: the same order, well inside a 1 ms tick.

The GID bytes are the same as a graph query's `endpoint_gid`
(`get_publishers_info_by_topic`), so a GID resolves to a node name there.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import time
from typing import Any

from rclpy.serialization import deserialize_message

from ..loop.commander import gid_hex

__all__ = ["GidTaker", "GraphNames", "gid_hex", "publisher_names"]

#: rmw/types.h, Jazzy (it was 24 before Iron)
RMW_GID_STORAGE_SIZE = 16
#: rcl/types.h
RCL_RET_OK = 0
RCL_RET_SUBSCRIPTION_TAKE_FAILED = 401
#: rmw's name for an endpoint whose node it has not heard of yet
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
#: first buffer size; rmw grows it when a message is larger
_INITIAL_CAPACITY = 256


class _Allocator(ctypes.Structure):
    _fields_ = [("allocate", ctypes.c_void_p), ("deallocate", ctypes.c_void_p),
                ("reallocate", ctypes.c_void_p), ("zero_allocate", ctypes.c_void_p),
                ("state", ctypes.c_void_p)]


class _Uint8Array(ctypes.Structure):  # rcutils_uint8_array_t == rcl_serialized_message_t
    _fields_ = [("buffer", ctypes.POINTER(ctypes.c_uint8)), ("buffer_length", ctypes.c_size_t),
                ("buffer_capacity", ctypes.c_size_t), ("allocator", _Allocator)]


class _Gid(ctypes.Structure):
    _fields_ = [("implementation_identifier", ctypes.c_char_p),
                ("data", ctypes.c_uint8 * RMW_GID_STORAGE_SIZE)]


class _MessageInfo(ctypes.Structure):
    _fields_ = [("source_timestamp", ctypes.c_int64), ("received_timestamp", ctypes.c_int64),
                ("publication_sequence_number", ctypes.c_uint64),
                ("reception_sequence_number", ctypes.c_uint64),
                ("publisher_gid", _Gid), ("from_intra_process", ctypes.c_bool)]


_LIBS: tuple[Any, Any] | None = None


def _libs() -> tuple[Any, Any]:
    """(librcl, librcutils), loaded once; OSError when they cannot be found."""
    global _LIBS
    if _LIBS is None:
        names = [ctypes.util.find_library(n) or f"lib{n}.so" for n in ("rcl", "rcutils")]
        rcl, rcutils = (ctypes.CDLL(name) for name in names)
        rcl.rcl_take_serialized_message.argtypes = [
            ctypes.c_void_p, ctypes.POINTER(_Uint8Array), ctypes.POINTER(_MessageInfo),
            ctypes.c_void_p]
        rcl.rcl_take_serialized_message.restype = ctypes.c_int
        rcutils.rcutils_get_default_allocator.restype = _Allocator
        rcutils.rcutils_uint8_array_init.argtypes = [
            ctypes.POINTER(_Uint8Array), ctypes.c_size_t, ctypes.POINTER(_Allocator)]
        rcutils.rcutils_uint8_array_init.restype = ctypes.c_int
        rcutils.rcutils_uint8_array_fini.argtypes = [ctypes.POINTER(_Uint8Array)]
        rcutils.rcutils_uint8_array_fini.restype = ctypes.c_int
        rcutils.rcutils_reset_error.restype = None
        _LIBS = (rcl, rcutils)
    return _LIBS


class GidTaker:
    """Takes the messages of one subscription with the GID of their publisher.

    Use it only while the subscription's handle is held (HotLoop holds it for
    the run). `take()` returns (message, gid bytes) or None when nothing is
    waiting; the message is the CDR bytes when the subscription is raw.
    OSError (no librcl) or RuntimeError at construction: the caller falls
    back to rclpy's take, without GIDs.
    """

    def __init__(self, subscription: Any) -> None:
        self.sub = subscription
        self.msg_type = subscription.msg_type
        self._rcl, self._rcutils = _libs()
        self._msg = _Uint8Array()
        allocator = self._rcutils.rcutils_get_default_allocator()
        ret = self._rcutils.rcutils_uint8_array_init(ctypes.byref(self._msg), _INITIAL_CAPACITY,
                                                     ctypes.byref(allocator))
        if ret != RCL_RET_OK:
            raise RuntimeError(f"rcutils_uint8_array_init failed ({ret})")
        self._info = _MessageInfo()
        self._pointer = subscription.handle.pointer
        self.raw = bool(getattr(subscription, "raw", False))  # give the bytes, undecoded

    def take(self) -> tuple[Any, bytes] | None:
        """The next message and its publisher's GID; None: none waiting."""
        ret = self._rcl.rcl_take_serialized_message(
            self._pointer, ctypes.byref(self._msg), ctypes.byref(self._info), None)
        if ret == RCL_RET_SUBSCRIPTION_TAKE_FAILED:
            self._rcutils.rcutils_reset_error()
            return None
        if ret != RCL_RET_OK:
            self._rcutils.rcutils_reset_error()
            raise RuntimeError(f"rcl_take_serialized_message on "
                               f"{self.sub.topic_name} failed ({ret})")
        data = ctypes.string_at(self._msg.buffer, self._msg.buffer_length)
        gid = bytes(self._info.publisher_gid.data)
        return (data if self.raw else deserialize_message(data, self.msg_type)), gid

    def close(self) -> None:
        if self._msg.buffer:
            self._rcutils.rcutils_uint8_array_fini(ctypes.byref(self._msg))


def publisher_names(node: Any, topic: str) -> dict[bytes, str]:
    """GID -> "namespace/node" of every publisher the graph knows on `topic`."""
    out: dict[bytes, str] = {}
    for info in node.get_publishers_info_by_topic(topic):
        if info.node_name == UNKNOWN_NODE:
            continue  # the endpoint is known, its node's name not yet
        ns = info.node_namespace.rstrip("/")
        out[bytes(info.endpoint_gid)[:RMW_GID_STORAGE_SIZE]] = f"{ns}/{info.node_name}"
    return out


class GraphNames:
    """GID -> name of the publishers on one topic, from the graph, cached.

    Why cached: the commander rule asks for a name when it first hears a GID;
    a lookup costs a graph query, so an unknown GID refreshes the snapshot at
    most every `min_interval` seconds (a burst from an unnamed publisher does
    not query the graph per message).
    """

    def __init__(self, node: Any, topic: str, min_interval: float = 0.05) -> None:
        self.node = node
        self.topic = topic
        self.min_interval_ns = int(min_interval * 1e9)
        self.names: dict[bytes, str] = {}
        self._refreshed_ns: int | None = None

    def refresh(self) -> dict[bytes, str]:
        self.names = publisher_names(self.node, self.topic)
        self._refreshed_ns = time.monotonic_ns()
        return self.names

    def __call__(self, gid: bytes) -> str | None:
        name = self.names.get(gid)
        if name is None and (self._refreshed_ns is None or time.monotonic_ns()
                             - self._refreshed_ns >= self.min_interval_ns):
            name = self.refresh().get(gid)
        return name
