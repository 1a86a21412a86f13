"""The controller on another "host": its own network namespace, DDS over a veth link.

scripts/netns_controller.sh makes two namespaces joined by a veth pair
(10.200.0.1 plant side, 10.200.0.2 controller side); the realtime loop must
close across it, with either discovery setting of docs/HIL.md, and the
samples must really cross the link (veth byte counters; Fast DDS's shared
memory is switched off, as it would bypass the link). Needs root and
iproute2; skipped with the reason otherwise.
"""

from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess

import pytest

from conftest import REPO_ROOT, wait_until
from nodes_support import assert_answered_or_held

pytestmark = pytest.mark.timeout(120)

SCRIPT = REPO_ROOT / "scripts" / "netns_controller.sh"
CONFIG = REPO_ROOT / "config" / "rig_accel_only.yaml"
DURATION = 3.0
_names = itertools.count()


def netns_unavailable() -> str | None:
    if os.geteuid() != 0:
        return "network namespaces need root"
    if shutil.which("ip") is None:
        return "'ip' (iproute2) is not installed: apt-get install -y iproute2"
    name = f"psrprobe{os.getpid() % 100000}"
    made = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True)
    if made.returncode != 0:
        return f"cannot create a network namespace here: {made.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True)
    return None


@pytest.fixture
def netns():
    reason = netns_unavailable()
    if reason:
        pytest.skip(reason)
    name = f"psr{os.getpid() % 100000}n{next(_names)}"
    subprocess.run(["bash", SCRIPT, "up", "--name", name], check=True, capture_output=True,
                   timeout=30)
    try:
        yield name
    finally:
        subprocess.run(["bash", SCRIPT, "down", "--name", name], capture_output=True, timeout=30)


def veth_bytes(name: str, side: str) -> tuple[int, int]:
    ns, dev = (f"{name}-plant", f"{name}-p") if side == "plant" else (f"{name}-ctrl",
                                                                      f"{name}-c")
    out = []
    for what in ("rx_bytes", "tx_bytes"):
        r = subprocess.run(["ip", "netns", "exec", ns, "cat",
                            f"/sys/class/net/{dev}/statistics/{what}"],
                           check=True, capture_output=True, text=True)
        out.append(int(r.stdout))
    return out[0], out[1]


def test_setup_is_idempotent_and_cleans_up(netns) -> None:
    again = subprocess.run(["bash", SCRIPT, "up", "--name", netns], capture_output=True,
                           text=True, timeout=30)
    assert again.returncode == 0, again.stderr
    status = subprocess.run(["bash", SCRIPT, "status", "--name", netns], capture_output=True,
                            text=True, timeout=30).stdout
    assert "10.200.0.1/24" in status and "10.200.0.2/24" in status
    # a half-torn setup (the veth gone) is repaired by `up`
    subprocess.run(["ip", "netns", "exec", f"{netns}-plant", "ip", "link", "del",
                    f"{netns}-p"], check=True)
    subprocess.run(["bash", SCRIPT, "up", "--name", netns], check=True, capture_output=True)
    status = subprocess.run(["bash", SCRIPT, "status", "--name", netns], capture_output=True,
                            text=True, timeout=30).stdout
    assert "10.200.0.1/24" in status and "10.200.0.2/24" in status, status
    # the repaired link carries traffic: a datagram from the plant side (or the ARP
    # request it needs first) arrives on the controller side
    rx0, _ = veth_bytes(netns, "ctrl")
    subprocess.run(["ip", "netns", "exec", f"{netns}-plant", "bash", "-c",
                    "echo probe > /dev/udp/10.200.0.2/9"], check=True, timeout=10)
    wait_until(lambda: veth_bytes(netns, "ctrl")[0] > rx0, 5.0,
               "bytes arriving on the repaired veth's controller side")
    for _ in range(2):
        down = subprocess.run(["bash", SCRIPT, "down", "--name", netns], capture_output=True,
                              text=True, timeout=30)
        assert down.returncode == 0, down.stderr
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    assert netns not in listed


@pytest.mark.parametrize("discovery", ["unicast", "multicast"])
def test_realtime_loop_closes_across_the_veth_link(netns, discovery, spawn, install_exe,
                                                   ros_env, tmp_path) -> None:
    run_across_the_link(netns, discovery, spawn, install_exe, ros_env, tmp_path)


def run_across_the_link(netns: str, discovery: str, spawn, install_exe, ros_env,
                        tmp_path) -> tuple[dict, int, int]:
    """The realtime loop, controller in its namespace; checks it closed across the link.

    Returns the plant's stats, the controller's answer count and the sample count.
    """
    domain = ros_env["ROS_DOMAIN_ID"]

    def on(side: str, exe: str, *args: str, name: str):
        return spawn(["bash", SCRIPT, "exec", side, "--name", netns, "--discovery", discovery,
                      "--domain", domain, "--", install_exe(exe), "--ros-args",
                      "--params-file", CONFIG, "-p", "mode:=realtime",
                      "-p", f"duration:={DURATION}", *args], name=name)

    stats_path = tmp_path / "plant_stats.json"
    rx0, _ = veth_bytes(netns, "ctrl")
    ctrl = on("ctrl", "pi_controller", name="pi_controller@ctrl")
    on("plant", "road_profile", name="road_profile@plant")
    metrics = on("plant", "rms_metrics", "-p", f"summary_path:={tmp_path / 'metrics.json'}",
                 name="rms_metrics@plant")
    plant = on("plant", "plant", "-p", f"stats_path:={stats_path}", name="plant@plant")
    assert plant.wait(60) == 0, spawn.output(plant)[-3000:]
    assert metrics.wait(20) == 0
    assert spawn.stop(ctrl) == 0
    rx1, _ = veth_bytes(netns, "ctrl")
    st = json.loads(stats_path.read_text())
    n = int(DURATION * 1000) + 1
    crossed = rx1 - rx0
    log = spawn.output(ctrl)
    answered = int(log.split("answered ")[1].split()[0])
    print(f"netns {discovery}: {st['latency_samples']}/{st['samples']} valve answers across "
          f"the link, latency p50/p99/p99.9 {st['latency_p50_ms']:.2f}/"
          f"{st['latency_p99_ms']:.2f}/{st['latency_p999_ms']:.2f} ms, overruns "
          f"{st['overruns']}, {crossed / 1e6:.2f} MB into the controller's namespace, "
          f"controller answered {answered}")
    assert st["samples"] == n
    # the loop closed across the link: every tick applied its answer or held and counted
    # that, and answers came back (what share in time is this machine's speed:
    # test_realtime_loop_answers_...)
    assert_answered_or_held(st)
    assert st["answers_on_time"] + st["answers_late"] >= 1 and answered > 0, \
        "the loop did not close across the link"
    assert st["rejected_voltages"] == 0
    assert crossed > 250 * n, "the samples did not cross the veth link"
    return st, answered, n


@pytest.mark.realtime
@pytest.mark.parametrize("discovery", ["unicast", "multicast"])
def test_realtime_loop_answers_nine_in_ten_across_the_veth_link(netns, discovery, spawn,
                                                               install_exe, ros_env,
                                                               tmp_path) -> None:
    st, answered, n = run_across_the_link(netns, discovery, spawn, install_exe, ros_env,
                                          tmp_path)
    assert st["latency_samples"] >= 0.9 * n
    assert answered >= 0.9 * n
