"""rosbag2 MCAP bags without rclpy: write, read, decode, recover.

Nodes (nodes/bag_recorder.py, nodes/bag_player.py) are thin rclpy shells over
this subpackage; the report and bag-recover commands use it directly, so they
run on a machine with no ROS installation.
"""

from .decode import Decoder
from .errors import BagError, BagExistsError, BagFormatError
from .metadata import BagMetadata, FileInformation, TopicMetadata, read_metadata, write_metadata
from .qos import QosProfile, dump_qos_string, parse_qos
from .reader import BagMessage, BagReader
from .writer import BagWriter

__all__ = [
    "BagError", "BagExistsError", "BagFormatError", "BagMessage", "BagMetadata", "BagReader",
    "BagWriter", "Decoder", "FileInformation", "QosProfile", "TopicMetadata",
    "dump_qos_string", "parse_qos", "read_metadata", "write_metadata",
]
