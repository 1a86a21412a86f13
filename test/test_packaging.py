"""Packaging tests: manifest, dependencies, and the colcon install in ament layout.

The manifest/dependency tests read the source tree only. The install tests need
``make setup`` (skipped without it, failed under CI; see conftest.py) and check
what ``ros2 run`` / ``ros2 launch`` would rely on: executables in
lib/<package>, the ament index marker, share/<package>/{package.xml,config},
and that ament_index_python finds the prefix.
"""

from __future__ import annotations

import ast
import configparser
import functools
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET

import pytest

from conftest import (
    DOMAIN_ID_MAX,
    DOMAIN_ID_MIN,
    INSTALL_LIB_DIR,
    INSTALL_PREFIX,
    INSTALL_SHARE_DIR,
    PACKAGE,
    REPO_ROOT,
    VENV_BIN,
    acquire_domain_id,
    install_environ,
    install_exe,
    require_install,
)

SOURCE_PACKAGE_DIR = REPO_ROOT / PACKAGE

# The executables of docs/ARCHITECTURE.md and their entry points.
EXPECTED_ENTRY_POINTS = {
    'road_profile': f'{PACKAGE}.nodes.road_profile:main',
    'plant': f'{PACKAGE}.nodes.plant:main',
    'pi_controller': f'{PACKAGE}.nodes.pi_controller:main',
    'rms_metrics': f'{PACKAGE}.nodes.rms_metrics:main',
    'bag_recorder': f'{PACKAGE}.nodes.bag_recorder:main',
    'bag_player': f'{PACKAGE}.nodes.bag_player:main',
    'rig_adapter': f'{PACKAGE}.nodes.rig_adapter:main',
    'pneumatic-suspension': f'{PACKAGE}.cli:main',
}

# Python libraries: import name -> (package.xml exec_depend key, requirements.txt name).
PYTHON_LIBRARIES = {
    'numpy': ('python3-numpy', 'numpy'),
    'scipy': ('python3-scipy', 'scipy'),
    'yaml': ('python3-yaml', 'pyyaml'),
    'matplotlib': ('python3-matplotlib', 'matplotlib'),
    'mcap': ('mcap', 'mcap'),
    'rosbags': ('rosbags', 'rosbags'),
}
# ROS packages that are neither *_msgs nor *_interfaces.
ROS_PYTHON_PACKAGES = {'rclpy', 'ament_index_python'}
# ROS C libraries ecu_controller links (package.xml build and exec depends)
ROS_C_PACKAGES = {'rcl', 'rcl_lifecycle', 'rcl_yaml_param_parser'}

# docs/ARCHITECTURE.md: model/ is plain Python (numpy, scipy, yaml only).
MODEL_ALLOWED_THIRD_PARTY = {'numpy', 'scipy', 'yaml'}


# ----------------------------------------------------------------- helpers

def is_ros_package(name: str) -> bool:
    return name in ROS_PYTHON_PACKAGES | ROS_C_PACKAGES or name.endswith(
        ('_msgs', '_interfaces', '_srvs'))


def ros_requirement(name: str) -> str:
    """PyPI distribution of a ROS 2 Jazzy package: rclpy -> ros-jazzy-rclpy."""
    return 'ros-jazzy-' + name.replace('_', '-')


def canonical(name: str) -> str:
    return name.lower().replace('_', '-').replace('.', '-')


def manifest_root() -> ET.Element:
    return ET.parse(REPO_ROOT / 'package.xml').getroot()


def exec_depends() -> set[str]:
    root = manifest_root()
    keys = {el.text.strip() for tag in ('exec_depend', 'depend') for el in root.iter(tag)}
    return keys


def requirement_names() -> set[str]:
    from packaging.requirements import Requirement

    names = set()
    for line in (REPO_ROOT / 'requirements.txt').read_text().splitlines():
        line = line.split('#', 1)[0].strip()
        if line and not line.startswith('-'):
            names.add(canonical(Requirement(line).name))
    return names


def source_modules() -> list[Path]:
    return sorted(p for p in SOURCE_PACKAGE_DIR.rglob('*.py') if '__pycache__' not in p.parts)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO_ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


_IMPORT_ERRORS = {'ImportError', 'ModuleNotFoundError', 'Exception', 'BaseException'}


def _catches_import_error(handler: ast.ExceptHandler) -> bool:
    if handler.type is None:
        return True
    types = handler.type.elts if isinstance(handler.type, ast.Tuple) else [handler.type]
    return any(isinstance(t, ast.Name) and t.id in _IMPORT_ERRORS for t in types)


class _ImportCollector(ast.NodeVisitor):
    """Absolute names of imported modules; ``optional`` = inside try/except ImportError."""

    def __init__(self, package: list[str]):
        self.package = package
        self.required: set[str] = set()
        self.optional: set[str] = set()
        self._guarded = 0

    def _add(self, name: str) -> None:
        (self.optional if self._guarded else self.required).add(name)

    def visit_Try(self, node):  # noqa: N802 (ast.NodeVisitor API)
        guarded = any(_catches_import_error(h) for h in node.handlers)
        self._guarded += guarded
        for stmt in node.body:
            self.visit(stmt)
        self._guarded -= guarded
        for stmt in [*node.handlers, *node.orelse, *node.finalbody]:
            self.visit(stmt)

    visit_TryStar = visit_Try

    def visit_Import(self, node):  # noqa: N802
        for alias in node.names:
            self._add(alias.name)

    def visit_ImportFrom(self, node):  # noqa: N802
        if node.level == 0:
            self._add(node.module)
        else:
            base = self.package[:len(self.package) - (node.level - 1)]
            self._add('.'.join(base + ([node.module] if node.module else [])))


def collect_imports(path: Path) -> _ImportCollector:
    package = module_name(path).split('.')
    if path.name != '__init__.py':
        package = package[:-1]
    collector = _ImportCollector(package)
    collector.visit(ast.parse(path.read_text(), filename=str(path)))
    return collector


def imported_modules(path: Path) -> set[str]:
    """Every module the file imports, optional ones included (relative ones resolved)."""
    imports = collect_imports(path)
    return imports.required | imports.optional


def third_party(modules: set[str]) -> set[str]:
    tops = {name.split('.')[0] for name in modules}
    return {top for top in tops if top not in sys.stdlib_module_names and top != PACKAGE}


def run_in_install_env(code: str, **kwargs) -> subprocess.CompletedProcess:
    """Run Python code with the venv interpreter and the install's environment."""
    return subprocess.run(
        [str(VENV_BIN / 'python'), '-c', code], env=install_environ(), cwd=kwargs.pop('cwd', None),
        capture_output=True, text=True, timeout=120, **kwargs)


def installed_site_packages() -> Path:
    matches = sorted(INSTALL_PREFIX.glob('lib/python3*/site-packages'))
    assert len(matches) == 1, f'expected one site-packages under {INSTALL_PREFIX}/lib: {matches}'
    return matches[0]


def is_symlink_install() -> bool:
    return any(installed_site_packages().glob('*.egg-link'))


# ----------------------------------------------------- manifest (source only)

def test_package_xml_is_a_valid_ament_python_manifest():
    # catkin_pkg is what colcon-ros parses package.xml with; if it rejects the
    # manifest, colcon silently builds the package as plain Python (no
    # AMENT_PREFIX_PATH hook) instead of failing.
    from catkin_pkg.package import parse_package

    pkg = parse_package(str(REPO_ROOT / 'package.xml'))  # validates (e.g. e-mail syntax)
    pkg.evaluate_conditions(os.environ)
    assert pkg.package_format == 3
    assert pkg.name == PACKAGE
    assert pkg.get_build_type() == 'ament_python'
    assert (REPO_ROOT / 'resource' / PACKAGE).is_file(), 'ament index marker source missing'


def test_exec_depends_cover_every_import_of_the_package():
    depends = exec_depends()
    missing, unknown = [], []
    for path in source_modules():
        # Imports guarded by `except ImportError` are optional: no exec_depend needed.
        for top in sorted(third_party(collect_imports(path).required)):
            where = path.relative_to(REPO_ROOT)
            if is_ros_package(top):
                key = top
            elif top in PYTHON_LIBRARIES:
                key = PYTHON_LIBRARIES[top][0]
            else:
                unknown.append(f'{where}: import {top}')
                continue
            if key not in depends:
                missing.append(f'{where}: import {top} needs <exec_depend>{key}</exec_depend>')
    assert not unknown, (
        'imports of libraries this packaging does not know: add them to package.xml, '
        'requirements.txt and PYTHON_LIBRARIES in test/test_packaging.py:\n' + '\n'.join(unknown))
    assert not missing, 'package.xml lacks exec_depends:\n' + '\n'.join(missing)


def test_every_exec_depend_is_installed_by_requirements_txt():
    requirements = requirement_names()
    by_key = {key: req for key, req in PYTHON_LIBRARIES.values()}
    problems = []
    for key in sorted(exec_depends()):
        if key in by_key:
            wanted = by_key[key]
        elif is_ros_package(key):
            wanted = ros_requirement(key)
        else:
            problems.append(f'{key}: no known PyPI distribution (extend PYTHON_LIBRARIES)')
            continue
        if canonical(wanted) not in requirements:
            problems.append(f'{key}: requirements.txt lacks {wanted}')
    assert not problems, '\n'.join(problems)


def test_layers_respect_the_architecture():
    model_dir, bag_dir = SOURCE_PACKAGE_DIR / 'model', SOURCE_PACKAGE_DIR / 'bag'
    problems = []
    for path in source_modules():
        where = path.relative_to(REPO_ROOT)
        modules = imported_modules(path)
        if model_dir in path.parents:
            for top in sorted(third_party(modules) - MODEL_ALLOWED_THIRD_PARTY):
                problems.append(f'{where}: model/ must not import {top}')
            for name in sorted(modules):
                inside = name == PACKAGE or name.startswith(f'{PACKAGE}.model')
                if name.startswith(PACKAGE) and not inside:
                    problems.append(f'{where}: model/ must not import {name}')
        if bag_dir in path.parents and 'rclpy' in third_party(modules):
            problems.append(f'{where}: bag/ must not import rclpy')
    assert not problems, '\n'.join(problems)


@pytest.mark.parametrize('name', sorted(EXPECTED_ENTRY_POINTS))
def test_entry_point_target_defines_main(name):
    module, func = EXPECTED_ENTRY_POINTS[name].split(':')
    path = REPO_ROOT.joinpath(*module.split('.')).with_suffix('.py')
    assert path.is_file(), f'{name}: {path.relative_to(REPO_ROOT)} does not exist'
    tree = ast.parse(path.read_text(), filename=str(path))
    defined = {n.name for n in tree.body if isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef))}
    defined |= {a.asname or a.name for n in tree.body if isinstance(n, ast.ImportFrom)
                for a in n.names}
    assert func in defined, f'{name}: {path.relative_to(REPO_ROOT)} defines no {func}()'


# ---------------------------------------------------------------- the install

def test_install_entry_points_match_the_architecture():
    require_install()
    egg_infos = list(installed_site_packages().glob(f'{PACKAGE}*.egg-info'))
    if not egg_infos:  # --symlink-install keeps the egg-info in build/
        egg_infos = list((REPO_ROOT / 'build' / PACKAGE).glob(f'{PACKAGE}*.egg-info'))
    assert len(egg_infos) == 1, f'expected one installed egg-info: {egg_infos}'
    parser = configparser.ConfigParser(delimiters=('=',))
    parser.optionxform = str
    parser.read(egg_infos[0] / 'entry_points.txt')
    installed = {k: v.replace(' ', '') for k, v in parser['console_scripts'].items()}
    assert installed == EXPECTED_ENTRY_POINTS


@pytest.mark.parametrize('name', sorted(EXPECTED_ENTRY_POINTS))
def test_executable_is_installed_in_lib_with_the_venv_shebang(name):
    path = install_exe(name)
    assert path.parent == INSTALL_LIB_DIR
    assert os.access(path, os.X_OK), f'{path} is not executable'
    first_line = path.read_text().splitlines()[0]
    assert first_line.startswith('#!'), f'{path}: no shebang'
    interpreter = Path(first_line[2:].split()[0])
    # The venv's python, not the system's: it must see rclpy and numpy.
    assert interpreter.parent == VENV_BIN, f'{path}: shebang {first_line!r}'
    assert os.access(interpreter, os.X_OK), f'{path}: {interpreter} is not executable'


_LOAD_ENTRY_POINTS = f'''
import importlib.metadata as md, json, sys, traceback
result = {{}}
for ep in md.distribution({PACKAGE!r}).entry_points:
    if ep.group != "console_scripts":
        continue
    try:
        func = ep.load()
        assert callable(func), func
        result[ep.name] = {{"file": sys.modules[func.__module__].__file__}}
    except BaseException:
        result[ep.name] = {{"error": traceback.format_exc()}}
print(json.dumps(result))
'''


@functools.lru_cache(maxsize=1)
def loaded_entry_points() -> dict:
    """Load every installed console_script in one subprocess (importing rclpy once)."""
    with tempfile.TemporaryDirectory() as cwd:  # outside the source tree
        result = run_in_install_env(_LOAD_ENTRY_POINTS, cwd=cwd)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize('name', sorted(EXPECTED_ENTRY_POINTS))
def test_entry_point_loads_in_the_install_environment(name):
    require_install()
    loaded = loaded_entry_points()
    assert name in loaded, f'{name} is not an installed console_script: {sorted(loaded)}'
    assert 'error' not in loaded[name], loaded[name]['error']
    loaded_from = Path(loaded[name]['file'])
    if not is_symlink_install():
        assert INSTALL_PREFIX in loaded_from.parents, f'{name} loaded from {loaded_from}'


def test_cli_help_runs_from_lib_and_from_the_venv_path(tmp_path):
    cli = install_exe('pneumatic-suspension')
    env = install_environ()
    on_path = VENV_BIN / 'pneumatic-suspension'
    # A launcher that runs lib/'s script (test_venv_cli.py runs it without the install sourced).
    assert repr(str(cli)) in on_path.read_text(), f'{on_path} should run {cli}'
    for command in ([str(cli), '--help'], ['pneumatic-suspension', '--help']):
        result = subprocess.run(command, env=env, cwd=tmp_path, capture_output=True, text=True,
                                timeout=120)
        assert result.returncode == 0, f'{command}: {result.stderr}'
        assert 'usage' in result.stdout.lower(), result.stdout


def test_ament_index_marker_manifest_and_hooks_are_installed():
    require_install()
    marker = INSTALL_PREFIX / 'share' / 'ament_index' / 'resource_index' / 'packages' / PACKAGE
    assert marker.is_file()
    installed_manifest = INSTALL_SHARE_DIR / 'package.xml'
    assert installed_manifest.read_bytes() == (REPO_ROOT / 'package.xml').read_bytes()
    # Only colcon's ament_python build task writes this hook; a package.xml
    # that does not parse gets a plain Python build without it.
    assert (INSTALL_SHARE_DIR / 'hook' / 'ament_prefix_path.dsv').is_file()


def test_ament_index_python_finds_the_install(tmp_path):
    require_install()
    code = (
        'from ament_index_python.packages import '
        'get_package_prefix, get_package_share_directory, get_packages_with_prefixes\n'
        f'print(get_package_prefix({PACKAGE!r}))\n'
        f'print(get_package_share_directory({PACKAGE!r}))\n'
        f'print(get_packages_with_prefixes()[{PACKAGE!r}])\n'
    )
    result = run_in_install_env(code, cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    prefix, share, indexed = result.stdout.split()
    assert Path(prefix) == INSTALL_PREFIX
    assert Path(share) == INSTALL_SHARE_DIR
    assert Path(indexed) == INSTALL_PREFIX
    assert str(INSTALL_PREFIX) in install_environ()['AMENT_PREFIX_PATH'].split(os.pathsep)


def test_install_environment_imports_the_installed_package(tmp_path):
    require_install()
    result = run_in_install_env(
        f'import {PACKAGE}, rclpy, sys; print({PACKAGE}.__file__); print(sys.executable)',
        cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    package_file, executable = result.stdout.split()
    expected_root = REPO_ROOT / 'build' / PACKAGE if is_symlink_install() else INSTALL_PREFIX
    assert expected_root in Path(package_file).parents, package_file
    assert Path(executable).parent == VENV_BIN


def test_installed_modules_match_the_source_tree():
    require_install()
    if is_symlink_install():
        pytest.skip('--symlink-install: the install links to the source tree')
    installed_dir = installed_site_packages() / PACKAGE
    source = {p.relative_to(SOURCE_PACKAGE_DIR): p.read_bytes() for p in source_modules()}
    installed = {p.relative_to(installed_dir): p.read_bytes()
                 for p in installed_dir.rglob('*.py') if '__pycache__' not in p.parts}
    not_installed = sorted(str(p) for p in source.keys() - installed.keys())
    assert not not_installed, (
        f'not installed (missing __init__.py in their package?): {not_installed}')
    stale = sorted(str(p) for p in installed.keys() - source.keys())
    assert not stale, f'installed but gone from the source (run make setup): {stale}'
    changed = sorted(str(p) for p in source if source[p] != installed[p])
    assert not changed, f'install is out of date (run make setup): {changed}'


def test_config_yaml_files_are_installed_to_share():
    require_install()
    source = {p.name: p.read_bytes() for p in (REPO_ROOT / 'config').glob('*.yaml')}
    assert source, 'config/ holds no *.yaml (one per paper case x configuration expected)'
    installed_dir = INSTALL_SHARE_DIR / 'config'
    installed = {p.name: p.read_bytes() for p in installed_dir.glob('*.yaml')}
    assert sorted(installed) == sorted(source)
    assert installed == source, 'installed config differs from config/ (run make setup)'


# ------------------------------------- the environment node tests rely on

TALKER = '''
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("packaging_talker")
pub = node.create_publisher(String, "packaging_chatter", 10)
print("talker ready", flush=True)
while rclpy.ok():
    pub.publish(String(data="hello"))
    rclpy.spin_once(node, timeout_sec=0.05)
'''

LISTENER = '''
import sys, time
import rclpy
from std_msgs.msg import String
rclpy.init()
node = rclpy.create_node("packaging_listener")
got = []
node.create_subscription(String, "packaging_chatter", lambda msg: got.append(msg.data), 10)
deadline = time.monotonic() + float(sys.argv[1])
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.1)
from rclpy.utilities import get_rmw_implementation_identifier
print(get_rmw_implementation_identifier(), "received" if got else "nothing", flush=True)
'''


def test_ros_env_connects_processes_in_its_domain_only(spawn, ros_env):
    python = str(VENV_BIN / 'python')
    talker = spawn([python, '-c', TALKER], name='talker')
    spawn.wait_for_output(talker, 'talker ready', timeout=60)

    same = spawn([python, '-c', LISTENER, '30'], name='listener_same_domain')
    assert spawn.exit_code(same, 90) == 0, spawn.output(same)
    assert 'rmw_fastrtps_cpp received' in spawn.output(same)

    other_id, lock_fd = acquire_domain_id()
    try:
        other_env = dict(ros_env, ROS_DOMAIN_ID=str(other_id))
        other = spawn([python, '-c', LISTENER, '3'], name='listener_other_domain', env=other_env)
        assert spawn.exit_code(other, 90) == 0, spawn.output(other)
    finally:
        os.close(lock_fd)
    assert 'rmw_fastrtps_cpp nothing' in spawn.output(other)


def test_domain_ids_are_exclusive_while_held(ros_env):
    held = [acquire_domain_id() for _ in range(5)]
    try:
        ids = [domain_id for domain_id, _ in held] + [int(ros_env['ROS_DOMAIN_ID'])]
        assert len(set(ids)) == len(ids), ids
        assert all(DOMAIN_ID_MIN <= i <= DOMAIN_ID_MAX for i in ids), ids
    finally:
        for _, fd in held:
            os.close(fd)


def _process_group_members(pgid: int) -> list[int]:
    members = []
    for stat in Path('/proc').glob('[0-9]*/stat'):
        try:
            fields = stat.read_text().rsplit(')', 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != 'Z':  # (state, ppid, pgrp, ...)
            members.append(int(stat.parent.name))
    return members


def test_spawn_stops_the_whole_process_group(spawn):
    # A leader that ignores SIGINT, with two children: all must be gone after stop().
    proc = spawn(['bash', '-c', 'trap "" INT; sleep 300 & sleep 300 & echo started; wait'],
                 name='group')
    spawn.wait_for_output(proc, 'started', timeout=10)
    assert len(_process_group_members(proc.pid)) == 3
    spawn.stop(proc, timeout=0.5)
    assert _process_group_members(proc.pid) == []
