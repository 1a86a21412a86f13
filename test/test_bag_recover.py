"""bag-recover: a bag cut anywhere gives back exactly the messages of its complete chunks."""

from __future__ import annotations

import functools
import tempfile
from pathlib import Path

import pytest
from rosbags.typesys import Stores, get_typestore

from pneumatic_suspension_ros.bag import BagError, BagFormatError, BagReader, BagWriter
from pneumatic_suspension_ros.bag.recover import main, recover_bag

TS = get_typestore(Stores.ROS2_JAZZY)
T = TS.types
POINT = "geometry_msgs/msg/PointStamped"
T0 = 1_760_000_000_000_000_000
N = 3000
MCAP_MAGIC, CHUNK_OPCODE = b"\x89MCAP0\r\n", 0x06


def point(k: int) -> bytes:
    m = T[POINT](header=T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=k), frame_id="road"),
        point=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=float(k)))
    return bytes(TS.serialize_cdr(m, POINT))


@functools.lru_cache(maxsize=1)
def _crashed_files() -> tuple[dict[str, bytes], tuple[int, ...]]:
    """Write N messages on two topics in 16 KiB chunks and 'die' without closing: the files
    left (named for a bag "crash") and the message counts at each chunk's flush."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "crash"
        w = BagWriter(path, chunk_size=16 * 1024, custom_data={"case": "random"}).open()
        w.add_topic("/a", POINT)
        w.add_topic("/b", POINT)
        flushed_counts = []
        for k in range(N):
            w.write("/a", point(k), T0 + 2 * k)
            w.write("/b", point(k), T0 + 2 * k + 1)
            if w._pending_bytes == 0:  # a chunk just reached the file
                flushed_counts.append(2 * (k + 1))
        w._stream.flush()
        w._stream.close()  # what SIGKILL leaves: flushed chunks, no summary, no metadata.yaml
        return ({p.name: p.read_bytes() for p in path.iterdir()}, tuple(flushed_counts))


def crashed_bag(path: Path, cut_from_end: int | None = None) -> tuple[Path, list[int]]:
    """A crashed bag "crash" at `path` (written once per session), its tail cut."""
    assert path.name == "crash"
    files, flushed_counts = _crashed_files()
    path.mkdir()
    for name, data in files.items():
        (path / name).write_bytes(data)
    mcap = path / f"{path.name}_0.mcap"
    assert set(files) == {mcap.name}
    if cut_from_end:
        with mcap.open("r+b") as f:
            f.truncate(mcap.stat().st_size - cut_from_end)
    return mcap, list(flushed_counts)


def values(bag, topic):
    reader = BagReader(bag)
    return [TS.deserialize_cdr(m.data, m.msgtype).point.z
            for m in reader.messages(topics=[topic])]


def chunk_ends(data: bytes) -> list[int]:
    """Where each Chunk record ends in an MCAP file (its framing: magic, then opcode u8,
    length u64 and content per record), read without the library under test."""
    pos, ends = len(MCAP_MAGIC), []
    assert data[:pos] == MCAP_MAGIC
    while pos + 9 <= len(data):
        opcode, length = data[pos], int.from_bytes(data[pos + 1:pos + 9], "little")
        pos += 9 + length
        if opcode == CHUNK_OPCODE and pos <= len(data):
            ends.append(pos)
    return ends


def complete_chunks_messages(data: bytes, size: int, flushed: list[int]) -> int:
    """The messages of the chunks wholly inside the first `size` bytes."""
    ends = chunk_ends(data)
    assert len(ends) == len(flushed) >= 3
    inside = [count for end, count in zip(ends, flushed) if end <= size]
    return inside[-1] if inside else 0


#: cuts into the file's tail; "end-N" cuts to N bytes after / before the end of the chunk
#: before the last (0: it ends exactly there)
CUTS = [0, 1, 17, 5000, 16 * 1024 + 100, "end+0", "end-1", "end+1"]


@pytest.mark.parametrize("cut", CUTS)
def test_recovered_messages_are_a_prefix(tmp_path, cut):
    bag = tmp_path / "crash"
    mcap, flushed = crashed_bag(bag)
    whole = mcap.read_bytes()
    if isinstance(cut, str):  # relative to the end of the chunk before the last
        cut = len(whole) - (chunk_ends(whole)[-2] + int(cut[3:]))
    with mcap.open("r+b") as f:
        f.truncate(len(whole) - cut)
    size_before = mcap.stat().st_size
    original_bytes = mcap.read_bytes()
    with pytest.raises(BagFormatError, match="bag-recover"):
        BagReader(bag)  # no metadata.yaml: told what to do

    result = recover_bag(bag)

    (f,) = result.files
    assert not f.was_complete and f.original is not None
    assert f.original.read_bytes() == original_bytes  # never lose recorded data
    assert f.bytes_kept + f.bytes_discarded == size_before
    a, b = values(bag, "/a"), values(bag, "/b")
    assert a == [float(k) for k in range(len(a))]
    assert b == [float(k) for k in range(len(b))]
    total = len(a) + len(b)
    # exactly what the complete chunks held, as the file's own framing says
    assert total == complete_chunks_messages(whole, size_before, flushed), (cut, total, flushed)
    meta = BagReader(bag).metadata
    assert meta.message_count == total
    assert meta.topic_message_counts == {"/a": len(a), "/b": len(b)}
    # kept from the "rosbag2" record the writer put in the file when it opened it
    assert meta.custom_data == {"case": "random"} and meta.ros_distro == "jazzy"


def test_recovery_is_idempotent_and_keeps_complete_files(tmp_path):
    bag = tmp_path / "crash"
    crashed_bag(bag, cut_from_end=100)
    first = recover_bag(bag)
    second = recover_bag(bag)
    assert second.files[0].was_complete and second.files[0].original is None
    assert second.messages == first.messages
    assert (bag / "crash_0.mcap.orig").exists()


def test_complete_bag_only_gets_its_metadata_rebuilt(tmp_path):
    bag = tmp_path / "ok"
    with BagWriter(bag) as w:
        w.add_topic("/a", POINT)
        for k in range(10):
            w.write("/a", point(k), T0 + k)
    (bag / "metadata.yaml").unlink()
    data = (bag / "ok_0.mcap").read_bytes()
    result = recover_bag(bag)
    assert result.files[0].was_complete and result.messages == 10
    assert (bag / "ok_0.mcap").read_bytes() == data
    assert BagReader(bag).metadata.topic_message_counts == {"/a": 10}


def test_existing_orig_is_never_overwritten(tmp_path):
    bag = tmp_path / "crash"
    crashed_bag(bag, cut_from_end=10)
    (bag / "crash_0.mcap.orig").write_bytes(b"precious")
    with pytest.raises(BagError, match=r"crash_0\.mcap\.orig"):
        recover_bag(bag)
    assert (bag / "crash_0.mcap.orig").read_bytes() == b"precious"
    assert (bag / "crash_0.mcap").stat().st_size > 0


def test_bad_inputs(tmp_path, capsys):
    assert main([str(tmp_path / "missing")]) == 2
    assert str(tmp_path / "missing") in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagFormatError, match="no .mcap"):
        recover_bag(tmp_path / "empty")
    junk = tmp_path / "junk"
    junk.mkdir()
    (junk / "junk_0.mcap").write_bytes(b"garbage, not MCAP")
    with pytest.raises(BagFormatError, match="junk_0.mcap.*not an MCAP"):
        recover_bag(junk)
    assert main([str(junk)]) == 2


def test_cli_prints_summary(tmp_path, capsys):
    bag = tmp_path / "crash"
    crashed_bag(bag, cut_from_end=3)
    assert main([str(bag)]) == 0
    out = capsys.readouterr().out
    assert "truncated, rewritten" in out and "/a:" in out
