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

from ..loop.managed import TRANSITIONS as MACHINE
from ..loop.managed import Transition as Label

TRANSITIONS = tuple(t.value for t in Label)
#: transition -> the primary state it leads to (from any state that has it)
GOAL = {t.value: goal for moves in MACHINE.values() for t, goal in moves.items()}
#: a request whose answer has not come is sent again after this long (then twice as
#: long, ...): rmw_fastrtps sends a response only if the client's response reader matched
#: the service's writer within 100 ms of the request ("failed to send response (timeout):
#: client will not receive response", ros2/rmw_fastrtps#467), and beside a busy process
#: a get_state went unanswered for 30 s that way (1 test in 80)
RESEND_AFTER_S = 1.0


class LifecycleError(RuntimeError):
    """A node that does not answer, or refuses a transition (one line: names both)."""


#: whether the node's process still runs (where the caller knows it)
Alive = Callable[[], bool]


def _running() -> bool:
    return True


def _target(name: str) -> str:
    return name if name.startswith("/") else "/" + name


class LifecycleClient:
    """Calls one node's lifecycle services from `node`, spun by `executor` while waiting."""

    def __init__(self, node: Node, target: str, executor: Any, timeout: float = 10.0,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.target = _target(target)
        self.node = node
        self.executor = executor
        self.timeout = timeout
        self.clock = clock
        #: the requests sent again ("get_state", "change_state configure", ...), for the record
        self.resent: list[str] = []
        self._change = node.create_client(ChangeState, f"{self.target}/change_state")
        self._get = node.create_client(GetState, f"{self.target}/get_state")
        self._transitions = node.create_client(GetAvailableTransitions,
                                               f"{self.target}/get_available_transitions")

    def _call(self, client: Any, request: Any, alive: Alive, what: str) -> tuple[Any, int]:
        """(the service's answer, how often the request was sent again: RESEND_AFTER_S);
        stops waiting once `alive()` says the node has ended (a caller that knows the
        node's process, as run_suite does)."""
        deadline = self.clock() + self.timeout
        while not client.service_is_ready():
            self._check(deadline, alive, f"{client.srv_name}: no such service within "
                                         f"{self.timeout:g} s (is {self.target} running?)")
            self.executor.spin_once(timeout_sec=0.02)
        wait, resends = RESEND_AFTER_S, 0
        while True:
            future = client.call_async(request)
            resend_at = self.clock() + wait
            while not future.done() and self.clock() < resend_at:
                self._check(deadline, alive,
                            f"{client.srv_name}: no answer within {self.timeout:g} s")
                self.executor.spin_once(timeout_sec=0.02)
            if future.done():
                break
            client.remove_pending_request(future)  # a late answer to it is dropped
            resends, wait = resends + 1, 2 * wait
            self.resent.append(what)
        if future.result() is None:
            raise LifecycleError(f"{client.srv_name}: no answer within {self.timeout:g} s")
        return future.result(), resends

    def _check(self, deadline: float, alive: Alive, timed_out: str) -> None:
        if not alive():
            raise LifecycleError(f"{self.target} ended while its lifecycle service was asked")
        if self.clock() > deadline:
            raise LifecycleError(timed_out)

    def get_state(self, alive: Alive = _running) -> str:
        reply, _ = self._call(self._get, GetState.Request(), alive, "get_state")
        return str(reply.current_state.label)

    def available_transitions(self, alive: Alive = _running) -> list[str]:
        reply, _ = self._call(self._transitions, GetAvailableTransitions.Request(), alive,
                              "get_available_transitions")
        return [str(t.transition.label) for t in reply.available_transitions]

    def change_state(self, transition: str, alive: Alive = _running) -> bool:
        """Ask for `transition` (configure, activate, ...); whether the node did it.

        A request sent again (its answer lost) that the node refuses may be refused
        because the first one already took it there: then its state says.
        """
        if transition not in TRANSITIONS:
            raise LifecycleError(f"transition {transition!r} is not one of "
                                 f"{', '.join(TRANSITIONS)}")
        request = ChangeState.Request()
        request.transition = Transition(label=transition)
        reply, resends = self._call(self._change, request, alive, f"change_state {transition}")
        if reply.success or not resends:
            return bool(reply.success)
        return self.get_state(alive) == GOAL[transition]

    def require(self, transition: str, goal: str, alive: Alive = _running) -> None:
        """`transition`, then the node must be in `goal` (LifecycleError naming both otherwise)."""
        ok = self.change_state(transition, alive)
        state = self.get_state(alive)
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

    def configure(self, node: str, leave_inactive: bool, alive: Alive = _running) -> str:
        """Configure `node` and check it is inactive; the line for the run's log."""
        self._client(node).require("configure", "inactive", alive)
        if not leave_inactive:
            return f"{node}: configured, checked inactive"
        return (f"{node}: configured, left inactive (valve 0 V); engage it with "
                f"`pneumatic-suspension lifecycle {node} activate` "
                f"(ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')})")

    def activate(self, node: str, alive: Alive = _running) -> str:
        self._client(node).require("activate", "active", alive)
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
