"""A stand-in test rig: the plant's truth re-expressed the way a real rig reports it.

Not a test module: test_hil_rig.py runs it as a process next to a plant whose
outputs are remapped to standin/*. It converts with plain physics, written
out here independently of model/rig.py, so the adapter is checked against a
sensor model and not against its own inverse:

  accelerometer  mounted with its x axis pointing down, reports specific force
                 (what an accelerometer measures: a - g_vector) in g, with a
                 constant bias of BIAS_G:  x = -(a_z + g) / g + BIAS_G
  pressure       gauge pressure in kPa:    p = (p_abs - P_ATM) / 1000
  displacement   string potentiometer in mm, pulled out as the body goes
                 down, on its y axis:      y = -1000 * z1
  ride height    an LVDT between body and wheel in mm on its x axis, reading
                 RIDE_HEIGHT_MM at static ride height and growing as the
                 suspension extends:       x = RIDE_HEIGHT_MM - 1000 * (z2 - z1)
  delta-P        the actuator's pressure difference in bar, from the force
                 on the rig's piston (area SP, the paper's Sp), with a zero
                 offset of DP_ZERO_BAR:    p = F / SP / 1e5 + DP_ZERO_BAR
                 (published before the ride height of the same sample)

Stamps pass through unchanged (the rig samples when the plant does).
Until the first sample it logs, on every change, how many readers each output
has matched ("stand-in rig: matched readers imu=1 ..."): a test waits for
that line instead of sleeping (a sample sent before its writer matched a
reader never reaches that reader).
"""

from __future__ import annotations

import sys

import rclpy
from geometry_msgs.msg import PointStamped
from rclpy.node import Node
from sensor_msgs.msg import FluidPressure, Imu, JointState

from pneumatic_suspension_ros.nodes.hot_loop import HotLoop
from pneumatic_suspension_ros.nodes.qos import QOS_SAMPLES

G = 9.80665
BIAS_G = 1.0 / 64.0
P_ATM = 1e5  # the model's p_at
RIDE_HEIGHT_MM = 250.0
SP = 3.5e-4  # the rig's piston area [m^2] (the paper's Sp)
DP_ZERO_BAR = 0.05


class StandinRig(Node):
    def __init__(self) -> None:
        super().__init__("standin_rig")
        self.pub_imu = self.create_publisher(Imu, "rig/imu", QOS_SAMPLES)
        self.pub_p = self.create_publisher(FluidPressure, "rig/pressure", QOS_SAMPLES)
        self.pub_d = self.create_publisher(PointStamped, "rig/displacement", QOS_SAMPLES)
        self.pub_dp = self.create_publisher(FluidPressure, "rig/delta_p", QOS_SAMPLES)
        self.pub_rh = self.create_publisher(PointStamped, "rig/ride_height", QOS_SAMPLES)
        self.subs = [
            self.create_subscription(Imu, "standin/accel", self.on_accel, QOS_SAMPLES),
            self.create_subscription(FluidPressure, "standin/pressure", self.on_pressure,
                                     QOS_SAMPLES),
            self.create_subscription(PointStamped, "standin/displacement", self.on_disp,
                                     QOS_SAMPLES),
            self.create_subscription(JointState, "standin/actuator_state", self.on_actuator,
                                     QOS_SAMPLES),
        ]
        self.imu = Imu()
        self.imu.header.frame_id = "rig_accelerometer"
        self.imu.orientation_covariance[0] = -1.0
        self.imu.angular_velocity_covariance[0] = -1.0
        self.imu.linear_acceleration_covariance[0] = 1e-6  # (g)^2 on x
        self.pressure = FluidPressure()
        self.pressure.header.frame_id = "rig_transducer"
        self.disp = PointStamped()
        self.disp.header.frame_id = "rig_string_pot"
        self.delta_p = FluidPressure()
        self.delta_p.header.frame_id = "rig_dp_transducer"
        self.ride_height = PointStamped()
        self.ride_height.header.frame_id = "rig_lvdt"
        self.count = 0

    def on_accel(self, msg: Imu) -> None:
        a = msg.linear_acceleration.z
        out = self.imu
        out.header.stamp = msg.header.stamp
        out.linear_acceleration.x = -(a + G) / G + BIAS_G
        out.linear_acceleration.y = 0.002       # cross-axis readings the adapter must ignore
        out.linear_acceleration.z = -0.001
        self.pub_imu.publish(out)
        self.count += 1

    def on_pressure(self, msg: FluidPressure) -> None:
        out = self.pressure
        out.header.stamp = msg.header.stamp
        out.fluid_pressure = (msg.fluid_pressure - P_ATM) / 1000.0
        self.pub_p.publish(out)

    def on_disp(self, msg: PointStamped) -> None:
        out = self.disp
        out.header.stamp = msg.header.stamp
        out.point.x = 0.0
        out.point.y = -1000.0 * msg.point.z
        out.point.z = 0.0
        self.pub_d.publish(out)

    def on_actuator(self, msg: JointState) -> None:
        dp = self.delta_p
        dp.header.stamp = msg.header.stamp
        dp.fluid_pressure = msg.effort[0] / SP / 1e5 + DP_ZERO_BAR
        self.pub_dp.publish(dp)
        out = self.ride_height
        out.header.stamp = msg.header.stamp
        out.point.x = RIDE_HEIGHT_MM - 1000.0 * msg.position[0]
        out.point.y = 3.0   # cross-axis readings the adapter must ignore
        out.point.z = -7.0
        self.pub_rh.publish(out)


    def readers(self) -> str:
        """How many readers each rig output has matched (what a test waits for)."""
        pubs = (("imu", self.pub_imu), ("pressure", self.pub_p), ("displacement", self.pub_d),
                ("delta_p", self.pub_dp), ("ride_height", self.pub_rh))
        return " ".join(f"{name}={pub.get_subscription_count()}" for name, pub in pubs)


def main() -> int:
    rclpy.init(args=sys.argv)
    node = StandinRig()
    hot = HotLoop(node, node.subs)
    node.get_logger().info("stand-in rig ready")
    readers = ""
    try:
        while rclpy.ok():
            hot.spin(0.05)
            if node.count == 0:  # until the first sample: say when a reader matches
                now = node.readers()
                if now != readers:
                    readers = now
                    node.get_logger().info(f"stand-in rig: matched readers {now}")
    except KeyboardInterrupt:
        pass
    finally:
        node.get_logger().info(f"stand-in rig: {node.count} accelerometer samples")
        hot.close()
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
