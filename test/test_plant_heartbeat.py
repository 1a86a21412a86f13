"""The plant's writers' heartbeat profile (nodes/dds_transport.use_heartbeat_profile).

Why: with Fast DDS's 3 s default heartbeat the plant's final flush waited
2.3-2.8 s for sprung_accel's acknowledgement at the end of every lockstep run.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from pneumatic_suspension_ros.nodes.dds_transport import HEARTBEAT_PROFILE, use_heartbeat_profile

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
