"""The loop's timing logic, free of ROS and of the wall clock.

Why a package of its own: the realtime tick scheduler, the lockstep
handshake, the answer store and the plant's statistics decide what the plant
steps with and when, and they are tested with a fake clock and scripted
arrivals in milliseconds of CPU (test/test_loop_*.py). The nodes only wire
them to rclpy: time comes in as a `now_ns` callable or explicit `now`
arguments, waiting as a `spin(timeout)` callable. Nothing here imports rclpy
or reads a clock itself.
"""
