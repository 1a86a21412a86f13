"""pi_controller: the PI(D) of paper eq. 20 on sprung acceleration (model.controller).

One valve_voltage answer per sprung_accel sample, stamped with that sample's
stamp, so the lockstep plant can match answer to sample. Gains and limits
are parameters that may change while running; the core validates them.
"""

from __future__ import annotations

import math
from array import array

from rcl_interfaces.msg import SetParametersResult
from rclpy.parameter import Parameter
from sensor_msgs.msg import Imu, JointState

from ..model.controller import PIDController
from ..model.params import ControllerParams, ParameterError
from .common import (
    OK,
    QOS_SAMPLES,
    STOP,
    WARN,
    Diagnostics,
    HotLoop,
    SuspensionNode,
    run_node,
    sched_priority_param,
)


class PiControllerNode(SuspensionNode):
    """PI controller: sprung_accel (Imu) -> valve_voltage (JointState effort, V)."""

    NAME = "pi_controller"
    GROUPS = ("controller",)
    MUTABLE_GROUPS = ("controller",)
    NODE_PARAMS = (sched_priority_param(),)

    def __init__(self) -> None:
        super().__init__()
        params = self.groups["controller"]
        assert isinstance(params, ControllerParams)
        self.ctrl = PIDController(params, self.run_params.dt)
        self.answered = 0
        self.rejected = 0
        self.saturated = 0
        self.last_stamp = (-1, 0)
        self.pub = self.create_publisher(JointState, "valve_voltage", QOS_SAMPLES)
        self.sub = self.create_subscription(Imu, "sprung_accel", self._on_accel, QOS_SAMPLES)
        self.msg = JointState()
        self.msg.name = ["servo_valve"]
        self.msg.effort = array("d", [0.0])
        self.add_on_set_parameters_callback(self._on_set_parameters)
        self.diagnostics = Diagnostics(self, self._status, counter=lambda: self.answered)
        if self.run_params.configuration != "integrated":
            self.get_logger().info(
                f"configuration {self.run_params.configuration}: the plant ignores valve_voltage")
        self._log_gains("gains")

    def _log_gains(self, what: str) -> None:
        p = self.ctrl.params
        self.get_logger().info(f"{what}: kp={p.kp:g} V/(m/s^2), Ti={p.Ti:g} s, Td={p.Td:g} s, "
                               f"a_ref={p.a_ref:g}, u in [{p.u_min:g}, {p.u_max:g}] V")

    def _on_accel(self, msg: Imu) -> None:
        stamp = msg.header.stamp
        key = (stamp.sec, stamp.nanosec)
        a = msg.linear_acceleration.z
        if key <= self.last_stamp or not math.isfinite(a):
            self.rejected += 1  # a repeat, out of order, or garbage: never answered twice
            return
        self.last_stamp = key
        out = self.msg
        out.effort[0] = self.ctrl.update(a)
        out.header.stamp = stamp
        self.pub.publish(out)
        self.answered += 1
        if self.ctrl.saturated:
            self.saturated += 1

    def _on_set_parameters(self, params: list[Parameter]) -> SetParametersResult:
        changes = {}
        for p in params:
            if p.name.startswith("controller."):
                value = p.value
                if isinstance(value, int) and not isinstance(value, bool):
                    value = float(value)
                changes[p.name[len("controller."):]] = value
        if not changes:
            return SetParametersResult(successful=True)
        try:
            new = self.ctrl.params.replace(**changes)
        except (ParameterError, TypeError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        self.ctrl.params = new  # the integral is kept: a bumpless gain change
        self._log_gains("gains changed")
        return SetParametersResult(successful=True)

    def _status(self) -> tuple[int, str, dict[str, object]]:
        p = self.ctrl.params
        level = WARN if self.rejected else OK
        return level, "running", {
            "answered": self.answered, "rejected_samples": self.rejected,
            "saturated_samples": self.saturated, "kp": p.kp, "Ti": p.Ti, "Td": p.Td,
            "u_min": p.u_min, "u_max": p.u_max, "last_voltage": self.ctrl.output,
        }

    def run(self) -> int:
        hot = HotLoop(self, [self.sub])
        try:
            while not self.done and not STOP:
                hot.spin(0.05)
        finally:
            hot.close()
        self.on_shutdown()
        return self.exit_code

    def on_shutdown(self) -> None:
        self.get_logger().info(f"summary: answered {self.answered} samples, rejected "
                               f"{self.rejected}, saturated {self.saturated}")


def main(argv: list[str] | None = None) -> None:
    raise SystemExit(run_node(PiControllerNode, argv))


if __name__ == "__main__":
    main()
