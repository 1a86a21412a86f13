"""Thin rclpy shells around the core in pneumatic_suspension_ros.model.

One module per executable (road_profile, plant, pi_controller, rms_metrics);
the shared plumbing (parameters, QoS, diagnostics, signals, main) is in common.
"""
