"""Keep a node off Fast DDS's shared-memory transport (for the controller's fail-safe).

Why: a publish towards a reader whose process died (SIGKILL, power loss)
blocks in Fast DDS's shared-memory port health check for
`healthy_check_timeout_ms`, 1 s by default, once that reader's port is full;
rclpy holds the GIL during publish, so nothing else in the process runs
meanwhile. Measured in the controller (benchmarks/failsafe.py, plant
stand-in SIGKILLed): an answer's publish blocked 1000.5 ms and 2000.1 ms
(neither on CPU nor on the run queue), and the fail-safe 0 V left ~1 s late.
UDP has no such wait.

`FASTDDS_BUILTIN_TRANSPORTS=UDPv4` alone does not do it: with
`ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST` (the tests', run_suite's)
rmw_fastrtps replaces the transports with its own shared memory + UDP pair
and ignores that variable. So for LOCALHOST this installs a Fast DDS profile
that does what rmw does for that range (UDP on 127.0.0.1 only, unicast
discovery of the local participants, no multicast) minus shared memory, and
asks rmw to leave the transports alone (SYSTEM_DEFAULT). Other participants
keep their shared memory among themselves and talk UDP to this one.

Must run before rclpy.init (the participant is created there). A user's own
Fast DDS profile file, or a non-Fast DDS middleware, is left as it is.

The writers' heartbeat profile of the plant, road_profile and bag_player
(use_heartbeat_profile) is here too: the same kind of file, written and
respected the same way.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from collections.abc import Mapping, MutableMapping
from pathlib import Path

PROFILE_ENV = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")

#: rmw_fastrtps's LOCALHOST set-up (participant.cpp), without the shared-memory transport
UDP_LOCALHOST_PROFILE_TEMPLATE = """\
<?xml version="1.0" encoding="UTF-8" ?>
<!-- written by pneumatic_suspension_ros.nodes.dds_transport: {what} -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>udp_localhost</transport_id>
        <type>UDPv4</type>
{whitelist}        <maxInitialPeersRange>32</maxInitialPeersRange>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="udp_localhost_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <metatrafficUnicastLocatorList><locator/></metatrafficUnicastLocatorList>
          <initialPeersList>
{peers}          </initialPeersList>
        </builtin>
        <userTransports><transport_id>udp_localhost</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
{writers}  </profiles>
</dds>
"""


def localhost_profile(static_peers: str = "", writers: str = "") -> str:
    """The profile for LOCALHOST discovery; with ROS_STATIC_PEERS (`;`-separated) the
    peers are initial peers too and every interface may carry UDP, as rmw does
    for that pair (a controller on another host of a HIL link). `writers`: data
    writer profiles for the same file (Fast DDS reads one), e.g. HEARTBEAT_WRITER."""
    peers = [p.strip() for p in static_peers.split(";") if p.strip()]
    for peer in peers:
        if not all(c.isalnum() or c in ".-:_" for c in peer):
            raise ValueError(f"ROS_STATIC_PEERS: {peer!r} is not an address or host name")
    locators = "".join(f"            <locator><udpv4><address>{a}</address></udpv4></locator>\n"
                       for a in ["127.0.0.1", *peers])
    whitelist = "" if peers else (
        "        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>\n")
    what = (f"UDP, localhost and static peers {', '.join(peers)}" if peers
            else "UDP on 127.0.0.1 only")
    return UDP_LOCALHOST_PROFILE_TEMPLATE.format(what=what, whitelist=whitelist, peers=locators,
                                                 writers=writers)


#: the profile without static peers
UDP_LOCALHOST_PROFILE = localhost_profile()


def _profile_path(text: str, kind: str = "udp-localhost") -> Path:
    """The profile file, written once per content (atomically: nodes start in parallel)."""
    digest = hashlib.sha256(text.encode()).hexdigest()[:12]
    path = Path(tempfile.gettempdir()) / (
        f"pneumatic_suspension_ros-{kind}-{os.getuid()}-{digest}.xml")
    try:
        if path.read_text() == text:
            return path
    except OSError:
        pass
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)
    return path


def _rmw(env: Mapping[str, str]) -> str:
    """The middleware rclpy will load (unset or empty: Jazzy's default, Fast DDS)."""
    return env.get("RMW_IMPLEMENTATION", "rmw_fastrtps_cpp") or "rmw_fastrtps_cpp"


def avoid_shared_memory(env: MutableMapping[str, str] | None = None, writers: str = "") -> str:
    """Configure `env` (os.environ) so this process's participant uses UDP only;
    `writers` (data writer profiles) go into the LOCALHOST profile file with it.

    Returns what was done, for the node's log.
    """
    env = os.environ if env is None else env
    rmw = _rmw(env)
    if not rmw.startswith("rmw_fastrtps"):
        return f"transport: left to {rmw}"
    for key in PROFILE_ENV:
        if env.get(key):
            return (f"transport: the Fast DDS profile {env[key]} ({key}) decides; a "
                    "shared-memory transport there can delay the fail-safe by its health "
                    "check")
    range_ = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "")
    if env.get("ROS_LOCALHOST_ONLY") == "1":  # deprecated, but rcl still honours it
        env.pop("ROS_LOCALHOST_ONLY")
        range_ = "LOCALHOST"
    if range_ == "LOCALHOST":
        peers = env.get("ROS_STATIC_PEERS", "")
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(
            _profile_path(localhost_profile(peers, writers)))
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SYSTEM_DEFAULT"
        where = f"localhost and static peers {peers}" if peers.strip(" ;") else "127.0.0.1 only"
        return (f"transport: UDP on {where}, no shared memory (a publish to a dead "
                "reader's shared-memory port can block for 1 s)")
    builtin = env.get("FASTDDS_BUILTIN_TRANSPORTS", "")
    if builtin and builtin != "UDPv4":
        return (f"transport: FASTDDS_BUILTIN_TRANSPORTS={builtin} as set; with shared memory "
                "a publish to a dead reader can block the fail-safe for 1 s")
    env["FASTDDS_BUILTIN_TRANSPORTS"] = "UDPv4"
    return "transport: UDPv4 only, no shared memory"


#: every data writer of the process sends a heartbeat every 50 ms (use_heartbeat_profile: why)
HEARTBEAT_WRITER = """\
    <data_writer profile_name="heartbeat_writers" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>50000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
"""

#: the writers' Fast DDS profile of plant, road_profile and bag_player (unless the user gave
#: one); pi_controller has HEARTBEAT_WRITER in its UDP profile (avoid_shared_memory)
HEARTBEAT_PROFILE = f"""\
<?xml version="1.0" encoding="UTF-8"?>
<!-- pneumatic_suspension_ros plant, road_profile, bag_player: writers send a heartbeat every 50 ms -->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
{HEARTBEAT_WRITER}  </profiles>
</dds>
"""


def use_heartbeat_profile(env: MutableMapping[str, str] | None = None) -> str | None:
    """Point Fast DDS at HEARTBEAT_PROFILE (before rclpy.init); the file's path, or None
    when a profile file is already set (it decides) or the rmw is not Fast DDS.

    Why: a reader acknowledges samples only on a heartbeat, and Fast DDS's
    default period is 3 s: after the last tick the plant's final flush
    waited 2.3-2.8 s for sprung_accel's acknowledgement in every lockstep
    run (measured, docs/NODES.md); with 50 ms it waits 0-0.35 s. And a
    sample a reader dropped while discovery had matched it one way only is
    sent again after the next heartbeat: a replayed plant's first answer came
    2.85 s late and bag_player's 2 s wait for acknowledgements ended before
    the repair did (the plant stalled at sample 261, loaded CI). While the
    samples flow the heartbeats cost 20 small messages a second per reader.
    """
    env = os.environ if env is None else env
    if not _rmw(env).startswith("rmw_fastrtps") or any(env.get(k) for k in PROFILE_ENV):
        return None
    path = str(_profile_path(HEARTBEAT_PROFILE, "plant-heartbeat"))
    env["FASTRTPS_DEFAULT_PROFILES_FILE"] = path
    return path


__all__ = ["HEARTBEAT_PROFILE", "HEARTBEAT_WRITER", "UDP_LOCALHOST_PROFILE", "avoid_shared_memory",
           "localhost_profile", "use_heartbeat_profile"]
