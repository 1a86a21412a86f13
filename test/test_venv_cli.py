"""The offline CLI from an activated venv alone, as a user without scripts/env.sh runs it.

`source .venv/bin/activate` gives PATH and VIRTUAL_ENV only: no PYTHONPATH to
the colcon install, no AMENT_PREFIX_PATH. The venv's `pneumatic-suspension`
used to be a link to the install's console script, which looks its entry point
up in the install's metadata and crashed with PackageNotFoundError there.
scripts/setup_env.sh now writes a launcher that puts the install on sys.path
itself; these tests run it in exactly that bare environment.
"""

from __future__ import annotations

import csv
import json
import os
from pathlib import Path
import shutil
import subprocess

from conftest import INSTALL_BASE, VENV_BIN, install_exe, require_install

LAUNCHER = VENV_BIN / 'pneumatic-suspension'


def activated_venv_environ() -> dict[str, str]:
    """What `source .venv/bin/activate` leaves in a clean login: the venv's bin, nothing of ROS."""
    env = {
        'PATH': str(VENV_BIN),
        'VIRTUAL_ENV': str(VENV_BIN.parent),
        'HOME': os.environ.get('HOME', '/tmp'),
        'LANG': 'C.UTF-8',
    }
    return env


def run_cli(args: list[str], cwd: Path, env: dict[str, str] | None = None,
            executable: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = activated_venv_environ() if env is None else env
    found = executable or shutil.which('pneumatic-suspension', path=env['PATH'])
    assert found is not None, f'pneumatic-suspension not on PATH={env["PATH"]}'
    return subprocess.run([str(found), *args], env=env, cwd=cwd, capture_output=True,
                          text=True, timeout=180)


def test_venv_cli_is_a_launcher_not_a_link_to_the_install_script():
    require_install()
    assert LAUNCHER.is_file() and os.access(LAUNCHER, os.X_OK), f'{LAUNCHER} missing: make setup'
    # The old link ran the install's script, which needs install/setup.bash sourced.
    assert not LAUNCHER.is_symlink(), f'{LAUNCHER} is a link to {os.readlink(LAUNCHER)}'
    assert shutil.which('pneumatic-suspension', path=str(VENV_BIN)) == str(LAUNCHER)
    # It runs the install's own script (one copy of the package, the nodes' copy).
    assert repr(str(install_exe('pneumatic-suspension'))) in LAUNCHER.read_text()


def test_venv_cli_help_runs_with_only_the_venv_on_path(tmp_path):
    require_install()
    result = run_cli(['--help'], cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    assert 'PackageNotFoundError' not in result.stderr
    assert result.stdout.startswith('usage: pneumatic-suspension'), result.stdout
    for command in ('simulate', 'reproduce', 'report', 'bag-recover'):
        assert command in result.stdout, f'{command} missing from --help: {result.stdout}'


def test_venv_cli_simulates_with_only_the_venv_on_path(tmp_path):
    require_install()
    out = tmp_path / 'out'
    result = run_cli(['simulate', '--case', '3', '--config', 'passive', '--duration', '0.1',
                      '--out', str(out)], cwd=tmp_path)
    assert result.returncode == 0, result.stderr
    with open(out / 'passive_step.csv', newline='') as f:
        rows = list(csv.DictReader(f))
    # 0.1 s at the 1 kHz control rate: t = 0 .. 0.1 s inclusive.
    assert len(rows) == 101, len(rows)
    assert float(rows[0]['t']) == 0.0
    assert abs(float(rows[-1]['t']) - 0.1) < 1e-9, rows[-1]['t']
    metrics = json.loads((out / 'passive_step_metrics.json').read_text())
    assert metrics['samples'] == 101
    assert metrics['duration'] == 0.1


def test_venv_cli_without_an_install_says_to_run_make_setup(tmp_path):
    """A launcher whose install is gone (make clean) names the missing path, no traceback."""
    require_install()
    moved = tmp_path / 'gone'
    copy = tmp_path / 'pneumatic-suspension'
    copy.write_text(LAUNCHER.read_text().replace(repr(str(INSTALL_BASE))[:-1],
                                                 repr(str(moved))[:-1]))
    copy.chmod(0o755)
    assert str(moved) in copy.read_text()
    result = run_cli(['--help'], cwd=tmp_path, executable=copy)
    assert result.returncode == 1
    assert f'{moved}' in result.stderr and 'make setup' in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr, result.stderr
