"""Process start/stop and the suite's graph, shared by run_suite.sh, the tests and the benchmarks.

ROS-free: :mod:`.procs` (sessions, logs, SIGINT -> SIGTERM -> SIGKILL with
deadlines, isolated ROS environments), :mod:`.graph` (which node runs with
which parameters, which writer waits for how many readers, how a run ends),
:mod:`.run` (running a graph to its end). ``python -m
pneumatic_suspension_ros.launch`` is run_suite.sh's launch part.
"""
