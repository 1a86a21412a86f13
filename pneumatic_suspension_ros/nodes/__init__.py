"""Thin rclpy shells around the core in pneumatic_suspension_ros.model.

One module per executable (road_profile, plant, pi_controller, rms_metrics,
bag_recorder, bag_player, rig_adapter), all started by process.run_node; the
shared plumbing is split by purpose: params (the parameter schema),
suspension_node (the node bases), process (signals, exit codes, run_node),
scheduling (CPU affinity, SCHED_FIFO), qos, stamps, diagnostics, hot_loop.
"""
