"""The writers' heartbeat profile (nodes/dds_transport.use_heartbeat_profile; the
controller's in its UDP profile, avoid_shared_memory).

Why: with Fast DDS's 3 s default heartbeat the plant's final flush waited
2.3-2.8 s for sprung_accel's acknowledgement at the end of every lockstep run.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from pneumatic_suspension_ros.nodes.dds_transport import (
    HEARTBEAT_PROFILE,
    HEARTBEAT_WRITER,
    UDP_LOCALHOST_PROFILE,
    avoid_shared_memory,
    use_heartbeat_profile,
)

NS = "{http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles}"


def test_the_profile_is_the_default_data_writer_with_a_50_ms_heartbeat():
    root = ET.fromstring(HEARTBEAT_PROFILE)
    writer = root.find(f"{NS}profiles/{NS}data_writer")
    assert writer is not None and writer.get("is_default_profile") == "true"
    period = writer.find(f"{NS}times/{NS}heartbeatPeriod")
    assert period is not None
    assert int(period.findtext(f"{NS}sec")) == 0
    assert int(period.findtext(f"{NS}nanosec")) == 50_000_000


def test_fast_dds_gets_the_profile_file_when_none_is_set():
    env: dict[str, str] = {}
    path = use_heartbeat_profile(env)
    assert path is not None and env["FASTRTPS_DEFAULT_PROFILES_FILE"] == path
    assert Path(path).read_text() == HEARTBEAT_PROFILE
    assert use_heartbeat_profile({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}) == path


def test_a_profile_file_the_user_set_or_another_rmw_is_left_alone():
    for env in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/x.xml"},
                {"FASTDDS_DEFAULT_PROFILES_FILE": "/y.xml"},
                {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):
        before = dict(env)
        assert use_heartbeat_profile(env) is None
        assert env == before


def _writer_period_ns(root: ET.Element) -> int:
    writer = root.find(f"{NS}profiles/{NS}data_writer")
    assert writer is not None and writer.get("is_default_profile") == "true"
    period = writer.find(f"{NS}times/{NS}heartbeatPeriod")
    assert period is not None
    return int(period.findtext(f"{NS}sec")) * 1_000_000_000 + int(period.findtext(f"{NS}nanosec"))


def test_the_controllers_udp_profile_carries_the_50_ms_heartbeat_writer():
    """pi_controller's one profile file (LOCALHOST): UDP only, and its writers' heartbeat
    (a valve command dropped in a one-way discovery window is sent again within 50 ms)."""
    env = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    note = avoid_shared_memory(env, writers=HEARTBEAT_WRITER)
    assert "UDP on 127.0.0.1 only" in note
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    root = ET.fromstring(Path(env["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text())
    participant = root.find(f"{NS}profiles/{NS}participant")
    assert participant is not None and participant.get("is_default_profile") == "true"
    assert participant.findtext(f"{NS}rtps/{NS}useBuiltinTransports") == "false"
    assert _writer_period_ns(root) == 50_000_000
    assert use_heartbeat_profile(env) is None  # the file is set: nothing more to load
    # without writers: the same UDP profile as before, no data writer in it
    plain: dict[str, str] = {"ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    avoid_shared_memory(plain)
    bare = ET.fromstring(Path(plain["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text())
    assert bare.find(f"{NS}profiles/{NS}data_writer") is None
    assert Path(plain["FASTRTPS_DEFAULT_PROFILES_FILE"]).read_text() == UDP_LOCALHOST_PROFILE


def test_off_localhost_the_controller_gets_udp_builtins_and_the_heartbeat_file():
    env: dict[str, str] = {}
    assert avoid_shared_memory(env, writers=HEARTBEAT_WRITER) == (
        "transport: UDPv4 only, no shared memory")
    assert env["FASTDDS_BUILTIN_TRANSPORTS"] == "UDPv4"
    assert "FASTRTPS_DEFAULT_PROFILES_FILE" not in env
    path = use_heartbeat_profile(env)
    assert path is not None and _writer_period_ns(ET.fromstring(Path(path).read_text())) \
        == 50_000_000
