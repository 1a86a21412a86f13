"""A node process from start to exit: CLI, params files, signals, exit codes, run_node.

Why one run_node for every executable: each refuses what the core refuses
with the core's message and exits the same way (0 done or on SIGINT/SIGTERM,
1 on a bad parameter, file or start-up error, 2 on CLI misuse).
"""

from __future__ import annotations

import argparse
import faulthandler
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import rclpy
import yaml
from rclpy.signals import SignalHandlerOptions

from ..model.config_io import load_suite_config
from ..model.params import ParameterError
from .scheduling import set_fair_slice, set_realtime_priority, set_timer_slack
from .stop import EXIT_ERROR, EXIT_OK, EXIT_USAGE, STOP, StopFlag

if TYPE_CHECKING:
    from .suspension_node import ParamNode

_ROS_ARGS_HELP = (
    "ROS arguments go after --ros-args: --params-file FILE (config/*.yaml), "
    "-p name:=value, -r from:=to (topics are relative, so remaps work), "
    "--log-level LEVEL")


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """(non-ROS args, ROS args) the way rcl splits them (--ros-args ... [--])."""
    plain: list[str] = []
    ros: list[str] = []
    inside = False
    for arg in argv:
        if arg == "--ros-args":
            inside = True
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            plain.append(arg)
    return plain, ros


def params_files(ros_args: Sequence[str]) -> list[str]:
    """The FILEs of every `--params-file FILE` among the ROS arguments."""
    files = []
    for i, arg in enumerate(ros_args):
        if arg == "--params-file" and i + 1 < len(ros_args):
            files.append(ros_args[i + 1])
    return files


def autostart_off_in(ros_args: Sequence[str], node: str) -> bool:
    """`autostart` false among the ROS arguments: `-p [node:]autostart:=false`, or a
    readable params file's `node` or `/**` section (a file YAML cannot read: not known)."""
    for i, arg in enumerate(ros_args):
        if arg == "-p" and i + 1 < len(ros_args):
            name, _, value = ros_args[i + 1].partition(":=")
            if name in ("autostart", f"{node}:autostart"):
                return value.strip().lower() == "false"
    off = False
    for path in params_files(ros_args):
        try:
            doc = yaml.safe_load(Path(path).read_text())
        except (OSError, yaml.YAMLError):
            continue
        if not isinstance(doc, dict):
            continue
        for section in ("/**", node, "/" + node):
            params = (doc.get(section) or {}).get("ros__parameters") \
                if isinstance(doc.get(section), dict) else None
            if isinstance(params, dict) and "autostart" in params:
                off = params["autostart"] is False
    return off


def _error(prog: str, message: str) -> None:
    # before (or instead of) a node, the only honest channel is stderr, one line
    sys.stderr.write(f"{prog}: error: {message}\n")
    sys.stderr.flush()


def run_node(node_cls: type[ParamNode], argv: Sequence[str] | None = None) -> int:
    """Parse the CLI, validate the params files with the core, run the node.

    Positional arguments are the node's own (ParamNode.add_arguments, e.g.
    bag_player's BAG); they reach its constructor as keyword arguments.
    Returns the exit code: 0 done or signalled, 1 bad parameter/file or one
    of the node's START_ERRORS, 2 CLI misuse (unknown argument).
    """
    # a crash in the middleware (SIGSEGV, SIGABRT) leaves every thread's Python stack in
    # the node's log, saying where it died, not only an exit code
    faulthandler.enable()
    argv = list(sys.argv if argv is None else argv)
    prog = node_cls.NAME
    plain, ros = split_ros_args(argv)
    parser = argparse.ArgumentParser(
        prog=prog, description=(node_cls.__doc__ or "").strip().splitlines()[0],
        epilog=_ROS_ARGS_HELP)
    node_cls.add_arguments(parser)
    cli = vars(parser.parse_args(plain[1:]))  # --help exits 0, anything unknown exits 2
    for path in params_files(ros):
        try:
            load_suite_config(path)
        except ParameterError as exc:
            if not (node_cls.DEFERS_START_ERRORS and autostart_off_in(ros, node_cls.NAME)):
                _error(prog, str(exc))
                return EXIT_ERROR
            # managed, autostart false: the node judges its own values at configure
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # rcl's argument errors (unknown ROS args, bad remap)
        _error(prog, f"invalid ROS arguments: {str(exc).splitlines()[0]}")
        return EXIT_USAGE
    STOP.second_sigint_exits = node_cls.SECOND_SIGINT_EXITS
    STOP.install()
    node: ParamNode | None = None
    try:
        try:
            node = node_cls(**cli)
        except (ParameterError, *node_cls.START_ERRORS) as exc:
            _error(prog, str(exc))
            return EXIT_ERROR
        except Exception as exc:  # rclpy's own parameter exceptions
            if type(exc).__name__.startswith(("InvalidParameter", "ParameterException")):
                _error(prog, str(exc).splitlines()[0])
                return EXIT_ERROR
            raise
        values = node.node_values
        if "sched_priority" in values and not set_realtime_priority(
                values["sched_priority"], node.get_logger()) and "sched_slice_us" in values:
            set_fair_slice(values["sched_slice_us"], node.get_logger())
        if "timer_slack_ns" in values:  # this thread runs the node's loop
            set_timer_slack(values["timer_slack_ns"], node.get_logger())
        try:
            return node.run()
        except KeyboardInterrupt:
            return EXIT_OK
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        STOP.restore()


__all__ = ["EXIT_ERROR", "EXIT_OK", "EXIT_USAGE", "STOP", "StopFlag", "params_files",
           "run_node", "split_ros_args"]
