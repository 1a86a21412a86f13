"""A lifecycle client (no ros2cli here): get, list and change a managed node's state.

`pneumatic-suspension lifecycle NODE get|list|configure|activate|deactivate|cleanup|shutdown`
is `ros2 lifecycle get/list/set` on the standard services; run_suite's bring-up
(launch: LaunchLifecycle) and the tests use LifecycleClient from Python.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import rclpy
from lifecycle_msgs.msg import Transition
from lifecycle_msgs.srv import ChangeState, GetAvailableTransitions, GetState
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from ..loop.managed import Transition as Label

TRANSITIONS = tuple(t.value for t in Label)


class LifecycleError(RuntimeError):
    """A node that does not answer, or refuses a transition (one line: names both)."""


def _target(name: str) -> str:
    return name if name.startswith("/") else "/" + name


class LifecycleClient:
    """Calls one node's lifecycle services from `node`, spun by `executor` while waiting."""

    def __init__(self, node: Node, target: str, executor: Any, timeout: float = 10.0) -> None:
        self.target = _target(target)
        #: whether the node's process still runs, where the caller knows it (run_suite)
        self.alive: Callable[[], bool] = lambda: True
        self.node = node
        self.executor = executor
        self.timeout = timeout
        self._change = node.create_client(ChangeState, f"{self.target}/change_state")
        self._get = node.create_client(GetState, f"{self.target}/get_state")
        self._transitions = node.create_client(GetAvailableTransitions,
                                               f"{self.target}/get_available_transitions")

    def _call(self, client: Any, request: Any) -> Any:
        """The service's answer; stops waiting once `self.alive()` says the node has ended."""
        deadline = time.monotonic() + self.timeout
        while not client.service_is_ready():
            self._check(deadline, f"{client.srv_name}: no such service within "
                                  f"{self.timeout:g} s (is {self.target} running?)")
            self.executor.spin_once(timeout_sec=0.02)
        future = client.call_async(request)
        while not future.done():
            self._check(deadline, f"{client.srv_name}: no answer within {self.timeout:g} s")
            self.executor.spin_once(timeout_sec=0.02)
        if future.result() is None:
            raise LifecycleError(f"{client.srv_name}: no answer within {self.timeout:g} s")
        return future.result()

    def _check(self, deadline: float, timed_out: str) -> None:
        if not self.alive():
            raise LifecycleError(f"{self.target} ended while its lifecycle service was asked")
        if time.monotonic() > deadline:
            raise LifecycleError(timed_out)

    def get_state(self) -> str:
        return str(self._call(self._get, GetState.Request()).current_state.label)

    def available_transitions(self) -> list[str]:
        reply = self._call(self._transitions, GetAvailableTransitions.Request())
        return [str(t.transition.label) for t in reply.available_transitions]

    def change_state(self, transition: str) -> bool:
        """Ask for `transition` (configure, activate, ...); whether the node did it."""
        if transition not in TRANSITIONS:
            raise LifecycleError(f"transition {transition!r} is not one of "
                                 f"{', '.join(TRANSITIONS)}")
        request = ChangeState.Request()
        request.transition = Transition(label=transition)
        return bool(self._call(self._change, request).success)

    def require(self, transition: str, goal: str) -> None:
        """`transition`, then the node must be in `goal` (LifecycleError naming both otherwise)."""
        ok = self.change_state(transition)
        state = self.get_state()
        if not ok or state != goal:
            raise LifecycleError(f"{self.target}: {transition} "
                                 f"{'refused' if not ok else 'did not reach ' + goal}; "
                                 f"state {state} (its log says why)")

    def close(self) -> None:
        for client in (self._change, self._get, self._transitions):
            self.node.destroy_client(client)


class LaunchLifecycle:
    """run_suite's lifecycle side (launch.run.LifecycleDriver): one client node for the run.

    `timeout` covers a node that is still starting (its Python import alone
    took 6 s on the shared 2-core test machine).
    """

    def __init__(self, timeout: float = 60.0) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
        self.node = rclpy.create_node("run_suite_lifecycle", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.timeout = timeout
        self.clients: dict[str, LifecycleClient] = {}

    def _client(self, name: str) -> LifecycleClient:
        if name not in self.clients:
            self.clients[name] = LifecycleClient(self.node, name, self.executor, self.timeout)
        return self.clients[name]

    def _client_of(self, node: str, alive: Callable[[], bool]) -> LifecycleClient:
        client = self._client(node)
        client.alive = alive
        return client

    def configure(self, node: str, leave_inactive: bool,
                  alive: Callable[[], bool] = lambda: True) -> str:
        """Configure `node` and check it is inactive; the line for the run's log."""
        self._client_of(node, alive).require("configure", "inactive")
        if not leave_inactive:
            return f"{node}: configured, checked inactive"
        return (f"{node}: configured, left inactive (valve 0 V); engage it with "
                f"`pneumatic-suspension lifecycle {node} activate` "
                f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})")

    def activate(self, node: str, alive: Callable[[], bool] = lambda: True) -> str:
        self._client_of(node, alive).require("activate", "active")
        return f"{node}: activated"

    def disengage(self, node: str) -> str | None:
        client = self._client(node)
        if client.get_state() != "active":
            return None
        client.require("deactivate", "inactive")
        return f"{node}: deactivated (not driving) before the nodes stop"

    def close(self) -> None:
        for client in self.clients.values():
            client.close()
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(
        prog="pneumatic-suspension lifecycle",
        description="Drive a managed node through its lifecycle services (ros2 lifecycle "
                    "get/list/set); the domain is ROS_DOMAIN_ID's.")
    p.add_argument("node", help="node name, e.g. pi_controller or /rig/pi_controller")
    p.add_argument("command", choices=("get", "list", *TRANSITIONS),
                   help="get: the state; list: the transitions it has now; else a transition")
    p.add_argument("--timeout", type=float, default=10.0,
                   help="seconds to wait for the node's services and answer (default 10)")
    args = p.parse_args(argv)
    if not args.timeout > 0:
        p.error(f"--timeout must be > 0, not {args.timeout!r}")
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(os.environ.get("ROS_DOMAIN_ID", "0")))
    node = rclpy.create_node("lifecycle_client", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    client = LifecycleClient(node, args.node, executor, args.timeout)
    try:
        if args.command == "get":
            print(client.get_state())
        elif args.command == "list":
            print("\n".join(client.available_transitions()))
        else:
            ok = client.change_state(args.command)
            # a node shut down has ended: no state to ask
            state = "finalized" if ok and args.command == "shutdown" else client.get_state()
            print(f"{client.target}: {args.command} {'done' if ok else 'refused'}; "
                  f"state {state}")
            return 0 if ok else 1
        return 0
    except LifecycleError as exc:
        print(f"pneumatic-suspension lifecycle: error: {exc}", file=sys.stderr)
        return 1
    finally:
        client.close()
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown(context=context)


__all__ = ["LaunchLifecycle", "LifecycleClient", "LifecycleError", "TRANSITIONS", "main"]
