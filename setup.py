"""ament_python build script for pneumatic_suspension_ros.

Built with `colcon build` (see scripts/setup_env.sh). This file must not import
the package itself: the build runs before its dependencies are importable.
"""

from glob import glob
import os
import xml.etree.ElementTree as ET

from setuptools import find_packages, setup

PACKAGE_NAME = 'pneumatic_suspension_ros'
HERE = os.path.dirname(os.path.abspath(__file__))


def _manifest_version():
    """Single source of truth for the version: package.xml."""
    root = ET.parse(os.path.join(HERE, 'package.xml')).getroot()
    return root.findtext('version').strip()


# Executables go to lib/<package> (ament layout: what `ros2 run` looks up).
# Node modules live in pneumatic_suspension_ros/nodes/, one per executable.
CONSOLE_SCRIPTS = [
    'road_profile = pneumatic_suspension_ros.nodes.road_profile:main',
    'plant = pneumatic_suspension_ros.nodes.plant:main',
    'pi_controller = pneumatic_suspension_ros.nodes.pi_controller:main',
    'rms_metrics = pneumatic_suspension_ros.nodes.rms_metrics:main',
    'bag_recorder = pneumatic_suspension_ros.nodes.bag_recorder:main',
    'bag_player = pneumatic_suspension_ros.nodes.bag_player:main',
    'rig_adapter = pneumatic_suspension_ros.nodes.rig_adapter:main',
    'pneumatic-suspension = pneumatic_suspension_ros.cli:main',
]


def _config_files():
    """config/*.yaml, relative to this file (data_files must be relative)."""
    found = glob(os.path.join(HERE, 'config', '*.yaml'))
    return sorted(os.path.relpath(path, HERE) for path in found)


setup(
    name=PACKAGE_NAME,
    version=_manifest_version(),
    packages=find_packages(exclude=['test', 'test.*', 'benchmarks', 'benchmarks.*']),
    data_files=[
        ('share/ament_index/resource_index/packages',
            ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/config', _config_files()),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='pneumatic_suspension_ros maintainers',
    maintainer_email='maintainers@example.com',
    description='Quarter-car pneumatic suspension with hydraulic actuator: '
                'ROS 2 nodes and offline simulation',
    license='Apache-2.0',
    entry_points={'console_scripts': CONSOLE_SCRIPTS},
)
