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

import sys
from collections.abc import Callable
from typing import Any

import lifecycle_msgs.msg
from rclpy.executors import SingleThreadedExecutor
from rclpy.lifecycle import LifecycleNodeMixin, LifecycleState, TransitionCallbackReturn

from ..loop.managed import HardwareStates
from ..model.params import ParameterError
from .params import NodeParam
from .stop import EXIT_ERROR, STOP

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


class ManagedHardware(LifecycleNodeMixin):
    """The lifecycle of a node that is the loop's hardware (plant, rig_adapter, road_profile).

    ros2_control's meaning of the states (loop/managed.HardwareStates): the
    node applies its parameters in configure_hardware() (a ParameterError or
    ValueError refuses configure, the value named in the log; a start value
    refused with autostart false, ParamNode.start_error, refuses it too), reads
    `self.hw.drives` where it would drive, and releases what configure made
    in release_hardware(), which its run loop calls once `self.released` is
    set (cleanup, error processing): a transition callback runs inside the
    loop's own wait, which must not lose its entities under it. make_safe()
    is the actuator's safe state (deactivate, error, shutdown). A node mixes
    this in after its ParamNode base and calls init_hardware() at the end of
    its __init__.
    """

    hw: HardwareStates

    def init_hardware(self) -> None:
        self.hw = HardwareStates()
        self.released = False
        self._fault: str | None = None
        self._refusal: str | None = None
        self._autostarting = False  # a refusal is then the process's one stderr line
        init_lifecycle(self, self._on_shutdown_transition)

    # -- what the node implements -------------------------------------------------
    def configure_hardware(self) -> None:
        """Apply the parameters: build, create publishers (raise to refuse)."""

    def release_hardware(self) -> None:
        """Undo configure_hardware (called from the node's run loop)."""

    def make_safe(self, why: str) -> None:
        """Leave the actuator safe (deactivate, error processing, shutdown)."""

    # -- transitions ----------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        why = self.start_error  # type: ignore[attr-defined]
        if why is None:
            try:
                self.configure_hardware()
            except (ParameterError, ValueError) as exc:
                why = str(exc)
        if why is not None:
            self._refusal = why
            if not self._autostarting:
                self.get_logger().error(f"configure refused: {why}")  # type: ignore[attr-defined]
            return FAILURE
        self.hw.configure()
        self.released = False
        self.get_logger().info("configured, inactive (not driving; activate to run)")  # type: ignore[attr-defined]
        return SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.hw.activate()
        self.get_logger().info("active: running")  # type: ignore[attr-defined]
        self._report()
        return SUCCESS

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.hw.deactivate()
        self.make_safe("deactivated")
        if self._fault is not None:
            return ERROR
        self.get_logger().info("inactive: not driving (activate to run again)")  # type: ignore[attr-defined]
        self._report()
        return SUCCESS

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.hw.cleanup()
        self.released = True
        self.get_logger().info("unconfigured: parameters released")  # type: ignore[attr-defined]
        return SUCCESS

    def on_error(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.hw.error()
        self.make_safe("error")
        self.get_logger().error(  # type: ignore[attr-defined]
            f"error processing ({self._fault or 'a transition failed'}): not driving; "
            "unconfigured")
        self._fault = None
        self.released = True
        self._report()
        return SUCCESS

    def _on_shutdown_transition(self, state: LifecycleState) -> TransitionCallbackReturn:
        if self.hw.shutdown() != "unconfigured":
            self.make_safe("shut down")
        self.finish()  # type: ignore[attr-defined]
        return SUCCESS

    def fault(self, why: str) -> None:
        """An error while active: safe, then deactivate -> error processing -> unconfigured."""
        self._fault = why
        if self.hw.drives:
            self.trigger_deactivate()

    def _report(self) -> None:
        diagnostics = getattr(self, "diagnostics", None)
        if diagnostics is not None:
            diagnostics.publish()

    # -- the run loop's parts -----------------------------------------------------
    def start_managed(self) -> None:
        """run()'s start: autostart (a refusal: one line on stderr, exit 1), or wait."""
        name = self.get_name()  # type: ignore[attr-defined]
        if self.get_parameter("autostart").value:  # type: ignore[attr-defined]
            self._autostarting = True
            why = autostart(self)
            self._autostarting = False
            if why is not None:
                sys.stderr.write(f"{name}: error: {self._refusal or why}\n")
                sys.stderr.flush()
                self.finish(EXIT_ERROR)  # type: ignore[attr-defined]
        else:
            self.get_logger().info(  # type: ignore[attr-defined]
                f"unconfigured: waiting for a lifecycle client (pneumatic-suspension "
                f"lifecycle {name} configure)")

    def spin_unconfigured(self, period: float = 0.05) -> None:
        """Unconfigured: only the node's services (lifecycle, parameters) and timers."""
        executor = SingleThreadedExecutor(context=self.context)  # type: ignore[attr-defined]
        executor.add_node(self)
        try:
            while not self.done and not STOP and not self.hw.configured:  # type: ignore[attr-defined]
                executor.spin_once(timeout_sec=period)
        finally:
            executor.remove_node(self)
            executor.shutdown()

    def managed_status(self, status: Callable[[], tuple[int, str, dict[str, Any]]]
                       ) -> tuple[int, str, dict[str, Any]]:
        """/diagnostics: the node's own status once configured, with lifecycle_state."""
        if not self.hw.configured:
            why = f"; configure refused: {self._refusal}" if self._refusal else ""
            return 0, f"{self.hw.state}: parameters not applied (configure){why}", \
                self.hw.values()
        level, text, values = status()
        if not self.hw.drives:
            text = f"inactive: not driving (activate to run); {text}"
        return level, text, {**values, **self.hw.values()}


__all__ = ["ERROR", "FAILURE", "ManagedHardware", "SUCCESS", "autostart", "autostart_param",
           "init_lifecycle", "state_label"]
