"""Test helper: a second publisher on valve_voltage (a stray controller).

It answers every sprung_accel sample at once with a fixed voltage, stamped
like the sample (so it races the real controller for each tick), and with
--period also publishes that voltage on its own, stamped with the newest
sample seen (a stray node that ignores the samples). Node `valve_intruder`,
namespace --namespace. Runs until SIGINT/SIGTERM; prints a JSON line with
how many commands it sent.

    python valve_intruder.py --voltage 7.125 --namespace /stray
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import Imu, JointState

from pneumatic_suspension_ros.nodes.dds_transport import use_heartbeat_profile

QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                 depth=1000, durability=DurabilityPolicy.VOLATILE)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--voltage", type=float, default=7.125)
    ap.add_argument("--namespace", default="/stray")
    ap.add_argument("--period", type=float, default=0.0,
                    help="also publish every PERIOD s on its own (0: only answer samples)")
    ap.add_argument("--no-answers", action="store_true", help="do not answer sprung_accel")
    ap.add_argument("--ready-reader", default="",
                    help="subscribe to this JointState topic only once our sprung_accel "
                         "reader and valve_voltage writer have both matched a peer: a plant "
                         "waiting for readers there waits until we can hear and answer it")
    ap.add_argument("--no-ready-command", action="store_true",
                    help="with --ready-reader: send no command before the run and signal "
                         "once our writer matched a valve_voltage reader (under the first-"
                         "heard rule a command would make us the commander); the plant's "
                         "wait_valve_publishers 2 then stands for its side of the match")
    ap.add_argument("--from-sample", type=int, default=0,
                    help="answer only samples from this index on (1 kHz stamps): the "
                         "controller is heard first")
    args = ap.parse_args()
    if args.ready_reader:  # acknowledgements within 50 ms, not Fast DDS's 3 s heartbeat
        use_heartbeat_profile()
    rclpy.init()
    node = Node("valve_intruder", namespace=args.namespace)
    # absolute topics: the intruder talks to the suite's own topics, not its namespace's
    pub = node.create_publisher(JointState, "/valve_voltage", QOS)
    out = JointState(name=["valve"], effort=[args.voltage])
    sent = 0
    stopped = []

    answered_at: list[float] = []  # wall time of the first and of the last answer

    def send(stamp: object) -> None:
        nonlocal sent
        out.header.stamp = stamp
        pub.publish(out)
        sent += 1
        now = time.time()
        answered_at[:] = [answered_at[0] if answered_at else now, now]

    first_ns = args.from_sample * 1_000_000

    matched = []

    def wait_for_readers() -> None:
        """Before the first answer: our writer matched every valve_voltage reader the graph
        shows (the plant's among them). The plant subscribes only once it sees a publisher
        and may run at once; an answer sent before our side of the match is lost, and a
        0.3 s lockstep run (0.12 s of wall time) once ended before it: nothing to refuse."""
        start = time.monotonic()
        while time.monotonic() < start + 5.0 and pub.get_subscription_count() < max(
                1, node.count_subscribers("/valve_voltage")):
            time.sleep(0.001)
        matched.append(round(time.monotonic() - start, 4))

    first_sample_at: list[float] = []  # wall time the first sample was taken

    def on_sample(msg: Imu) -> None:
        if not first_sample_at:
            first_sample_at.append(time.time())
        out.header.stamp = msg.header.stamp
        t_ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if not args.no_answers and t_ns >= first_ns:
            if not matched:
                wait_for_readers()
            send(msg.header.stamp)

    samples = node.create_subscription(Imu, "/sprung_accel", on_sample, QOS)
    ready_reader = []
    probed = []

    def signal_ready() -> None:
        # both sides of both matches: our reader knows the plant's writer, and the plant's
        # reader knows our writer, which only an acknowledgement shows (matched one way
        # only, the plant drops our answers until our next heartbeat: a 0.3 s lockstep
        # run, 81-95 ms of wall, ended with none of them heard 3 times in ~40 runs)
        if samples.get_publisher_count() < 1 or pub.get_subscription_count() < 1:
            return
        # one command before the run: a plant with commander_node set refuses it (counted
        # as ours, once); with the first-heard rule it would make us the commander, so
        # that rule's tests signal without it (--no-ready-command)
        if args.no_ready_command:
            pass
        elif not probed:
            pub.publish(out)
            probed.append(True)
        if args.no_ready_command or pub.wait_for_all_acked(Duration(seconds=0)):
            ready_reader.append(node.create_subscription(
                JointState, args.ready_reader, lambda _msg: None, QOS))
    if args.period > 0:
        node.create_timer(args.period, lambda: send(out.header.stamp))
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stopped.append(True))
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    print(json.dumps({"ready": True}), flush=True)
    while not stopped:
        executor.spin_once(timeout_sec=0.01 if args.ready_reader and not ready_reader
                           else 0.05)
        if args.ready_reader and not ready_reader:
            signal_ready()
    # (waited_s: how long the first answer waited for our writer's match; first_sample and
    # answered: wall times, of the first sample taken and of the first and the last answer,
    # to set beside the plant's log)
    print(json.dumps({"sent": sent, "waited_s": matched[0] if matched else None,
                      "first_sample": first_sample_at, "answered": answered_at}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
