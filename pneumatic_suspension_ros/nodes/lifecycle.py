"""Managed nodes: rclpy's standard lifecycle machine on a ParamNode, and its autostart.

Why rclpy's own machine (rclpy.lifecycle.LifecycleNodeMixin over rcl_lifecycle):
the services (<node>/change_state, get_state, get_available_states,
get_available_transitions, get_transition_graph) and the <node>/transition_event
topic are rcl's, so `ros2 lifecycle`, nav2's lifecycle manager or
nodes/lifecycle_client.py drive the node unchanged. The node's own publishers
stay plain: a LifecyclePublisher checks activation in Python on every publish,
where the node's ValveStates (loop/managed.py) already decides what is sent.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import lifecycle_msgs.msg
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from .params import NodeParam

#: transition callbacks' answers, for the node modules
SUCCESS = TransitionCallbackReturn.SUCCESS
FAILURE = TransitionCallbackReturn.FAILURE
ERROR = TransitionCallbackReturn.ERROR


def autostart_param() -> NodeParam:
    return NodeParam("autostart", True,
                     "configure and activate at start (a plain run works as before); false: "
                     "start unconfigured and wait for a lifecycle client (docs/HIL.md)")


def init_lifecycle(node: Any, on_shutdown: Callable[[LifecycleState], TransitionCallbackReturn]
                   ) -> None:
    """Give `node` (a ParamNode that also derives LifecycleNodeMixin) the lifecycle machine.

    The shutdown transition gets `on_shutdown`: ParamNode.on_shutdown() is
    the process's end (run() calls it), which the mixin would otherwise
    register as the transition's callback.
    """
    LifecycleNodeMixin.__init__(node)
    node._callbacks[lifecycle_msgs.msg.State.TRANSITION_STATE_SHUTTINGDOWN] = on_shutdown


def state_label(node: Any) -> str:
    """The node's current lifecycle state: unconfigured, inactive, active, finalized, ..."""
    return str(node._state_machine.current_state[1])


def autostart(node: Any) -> str | None:
    """Configure then activate, as a lifecycle manager would; None, or why it stopped."""
    if node.trigger_configure() != SUCCESS:
        return f"configure failed (state {state_label(node)})"
    if node.trigger_activate() != SUCCESS:
        return f"activate failed (state {state_label(node)})"
    return None


__all__ = ["ERROR", "FAILURE", "SUCCESS", "autostart", "autostart_param", "init_lifecycle",
           "state_label"]
