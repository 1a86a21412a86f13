<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pneumatic_suspension_ros</name>
  <version>0.1.0</version>
  <description>
    Quarter-car pneumatic suspension (GENSYS air spring) integrated with a
    hydraulic actuator and a PI controller on sprung acceleration: plant,
    road profile, controller, metrics and rosbag2 (MCAP) recording/playback
    as ROS 2 nodes, plus an offline simulation CLI.
  </description>
  <maintainer email="maintainers@example.com">pneumatic_suspension_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 client library and interfaces (rosdep keys = ROS package names). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>

  <!-- The native controller ecu_controller (ecu/node, C on rcl; setup.py compiles it). -->
  <build_depend>rcl</build_depend>
  <build_depend>rcl_lifecycle</build_depend>
  <build_depend>rcl_yaml_param_parser</build_depend>
  <build_depend>rcutils</build_depend>
  <build_depend>rmw</build_depend>
  <build_depend>rosidl_runtime_c</build_depend>
  <build_depend>sensor_msgs</build_depend>
  <build_depend>diagnostic_msgs</build_depend>
  <build_depend>rcl_interfaces</build_depend>
  <build_depend>lifecycle_msgs</build_depend>
  <exec_depend>rcl</exec_depend>
  <exec_depend>rcl_lifecycle</exec_depend>
  <exec_depend>rcl_yaml_param_parser</exec_depend>

  <!-- Python libraries (rosdep keys). -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- No rosdep keys are known for these two PyPI libraries, so they are named
       as on PyPI; `rosdep install` will not resolve them. They are installed
       from requirements.txt by scripts/setup_env.sh (pip install mcap rosbags). -->
  <exec_depend>mcap</exec_depend>
  <exec_depend>rosbags</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- Optional on a full ROS install; this repo lints with ruff (ruff.toml). -->
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
