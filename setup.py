"""ament_python build script for pneumatic_suspension_ros.

Built with `colcon build` (see scripts/setup_env.sh). This file must not import
the package itself: the build runs before its dependencies are importable.
"""

from glob import glob
import importlib.util
import os
import shutil
import sys
from pathlib import Path
import xml.etree.ElementTree as ET

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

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


def _ecu_build():
    """ecu/node/build.py, loaded by path (the package is not importable here)."""
    spec = importlib.util.spec_from_file_location(
        'ecu_build', os.path.join(HERE, 'ecu', 'node', 'build.py'))
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _install_ecu_controller(cmd, build_base, exe_dir):
    """Compile ecu_controller (C on rcl) into build_base, install it to exe_dir.

    Why here: the root stays an ament_python package, so `colcon build` and
    `make setup` build the native node through setup.py. No C compiler: one
    line, and ecu_controller.missing beside the executables says why (the
    Python suite stays usable); a compiler that fails fails the build.
    """
    ecu = _ecu_build()
    built = os.path.join(build_base, 'ecu', 'ecu_controller')
    try:
        note = ecu.build(Path(built))
    except ecu.BuildError as exc:
        raise SystemExit(str(exc)) from None
    os.makedirs(exe_dir, exist_ok=True)
    target = os.path.join(exe_dir, 'ecu_controller')
    missing = target + '.missing'
    for stale in (target, missing):
        if os.path.lexists(stale):
            os.remove(stale)
    if note is not None:
        print(note)
        with open(missing, 'w', encoding='utf-8') as f:
            f.write(note + '\n')
        return [missing]
    shutil.copy2(built, target)
    print(f'ecu_controller: built and installed {target}')
    return [target]


class InstallWithEcu(install):
    """install, then ecu_controller into lib/<package> (the install scripts dir)."""

    def run(self):
        super().run()
        build_base = self.get_finalized_command('build').build_base
        self._ecu_outputs = _install_ecu_controller(self, build_base, self.install_scripts)

    def get_outputs(self):
        return super().get_outputs() + list(getattr(self, '_ecu_outputs', []))


class DevelopWithEcu(develop):
    """develop (colcon --symlink-install), then ecu_controller beside the scripts."""

    def run(self):
        super().run()
        build_base = self.get_finalized_command('build').build_base
        _install_ecu_controller(self, build_base, self.script_dir)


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
    cmdclass={'install': InstallWithEcu, 'develop': DevelopWithEcu},
)
