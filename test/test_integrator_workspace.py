"""An integrator builds msg_defs/ in a colcon workspace of their own with exactly the README's steps.

The steps are read from the README ("Building the interface package in your workspace": the blocks
marked for this test) and run by bash in a temporary workspace, with an environment that has none of
the repository's .install/ in it. The venv is the repository's .venv/ (step 1 of the README is what
scripts/setup.sh did for it). Then a subscriber whose environment is only that workspace's
install/setup.bash (and the venv) receives calib_rig_msgs/ErrorState over DDS: from a publisher using
the repository's own build (.install/), and from a running cell. Its shared libraries and Python module
are checked to come from the workspace, so the package the integrator built is what did the work.
"""

from __future__ import annotations

import json
import math
import os
import re
import signal
import subprocess
import textwrap
import time
from pathlib import Path

import pytest
import yaml

REPO = Path(__file__).resolve().parents[1]
VENV = REPO / '.venv'
INSTALL = REPO / '.install'
SCRIPTS = REPO / 'test' / 'scripts'
README_SECTION = '### Building the interface package in your workspace'
MARKER = re.compile(r'<!-- test/test_integrator_workspace\.py runs the next block[^>]*-->\s*```bash\n(.*?)```', re.S)
# What the repository's own environment (.install/env.sh) or an activated venv may have set, and the
# wheels' bootstrap guard: this test's own interpreter was re-executed by ros-wheels-bootstrapper with
# LD_LIBRARY_PATH set, and a child inheriting the guard would not set it again.
REPO_ENV_NAMES = ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'LD_LIBRARY_PATH', 'CMAKE_PREFIX_PATH', 'VIRTUAL_ENV',
                  'CALIB_RIG_ROOT', 'COLCON_PREFIX_PATH', 'PYTHONHOME', '_ROS_WHEELS_BOOTSTRAP_COMPLETE')


def _readme_steps() -> tuple[str, str]:
    """The README's build block (step 2) and its per-shell block (step 3), as they stand."""
    text = (REPO / 'README.md').read_text()
    assert README_SECTION in text, f'README.md has no section "{README_SECTION}"'
    section = text[text.index(README_SECTION) + len(README_SECTION):]
    following = re.search(r'^#{1,3} ', section, re.M)
    section = section[:following.start()] if following else section
    blocks = [textwrap.dedent(block) for block in MARKER.findall(section)]
    assert len(blocks) == 2, f'expected 2 blocks marked for this test in the README section, found {len(blocks)}'
    return blocks[0], blocks[1]


def _integrator_env(base: dict[str, str], ws: Path) -> dict[str, str]:
    """`base` without anything that names the repository's build or venv: a fresh integrator's shell."""
    env = {k: v for k, v in base.items() if k not in REPO_ENV_NAMES}
    env['PATH'] = os.pathsep.join(p for p in env.get('PATH', '/usr/bin:/bin').split(os.pathsep)
                                  if p and not p.startswith(str(REPO)))
    env.update(CALIB_RIG=str(REPO), VENV=str(VENV), WS=str(ws))
    return env


def _bash(script: str) -> list[str]:
    # -e: stop at the first failing step. Not -u: colcon's setup.bash reads variables it may not have.
    return ['bash', '-c', 'set -eo pipefail\n' + script]


def _repo_shell(command: str) -> list[str]:
    """A process of the repository's own build: .install/env.sh, as every script of the cell sources it."""
    return ['bash', '-c', f'source "{INSTALL}/env.sh" && exec {command}']


@pytest.fixture(scope='module')
def workspace(tmp_path_factory):
    """The README's step 2 run in a fresh workspace: returns its path once `colcon build` succeeded."""
    if not (VENV / 'bin' / 'colcon').is_file():
        pytest.fail(f'{VENV}/bin/colcon is missing: run scripts/setup.sh (requirements.txt pins colcon)')
    if not (INSTALL / 'env.sh').is_file():
        pytest.fail(f'{INSTALL}/env.sh is missing: run scripts/setup.sh')
    build, _ = _readme_steps()
    ws = tmp_path_factory.mktemp('integrator') / 'ws'
    sources_before = sorted(p.relative_to(REPO) for p in (REPO / 'msg_defs').rglob('*'))
    log = ws.parent / 'build.log'
    started = time.monotonic()
    with open(log, 'wb') as out:
        proc = subprocess.run(_bash(build), env=_integrator_env(dict(os.environ), ws), cwd=ws.parent,
                              stdin=subprocess.DEVNULL, stdout=out, stderr=subprocess.STDOUT, timeout=600)
    took_s = time.monotonic() - started
    output = log.read_text(errors='replace')
    assert proc.returncode == 0, f'the README\'s build steps failed ({proc.returncode}):\n{output[-4000:]}'
    print(f'README step 2 (fix, colcon build) took {took_s:.1f} s')
    # The fix script ran on the venv and said what it did (a no-op after scripts/setup.sh).
    assert re.search(r'^fix_ros_wheel_cmake: (nothing to change|re-pointed \d+ CMake files)', output, re.M), output
    assert 'Finished <<< calib_rig_msgs' in output, output[-4000:]
    install = ws / 'install'
    assert (install / 'setup.bash').is_file()  # colcon-bash
    assert (install / 'calib_rig_msgs' / 'lib' / 'python3.11' / 'site-packages' / 'calib_rig_msgs').is_dir()
    # A symlinked source stays as it was: the build wrote nothing into the clone.
    assert sorted(p.relative_to(REPO) for p in (REPO / 'msg_defs').rglob('*')) == sources_before
    return ws


def _start_listener(processes, ws: Path, ros_env: dict[str, str], topic: str, timeout_s: float, log: Path):
    _, shell = _readme_steps()
    command = shell + f'\nexec python "{SCRIPTS / "workspace_message_listener.py"}" {topic} {timeout_s:g}\n'
    with open(log, 'wb') as err:
        return processes.start('workspace_listener', _bash(command), env=_integrator_env(ros_env, ws),
                               stdout=subprocess.PIPE, stderr=err)


def _received(listener, timeout_s: float, log: Path) -> dict:
    try:
        out, _ = listener.popen.communicate(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        pytest.fail(f'the workspace listener did not finish within {timeout_s} s:\n{log.read_text()[-3000:]}')
    assert listener.popen.returncode == 0, log.read_text(errors='replace')[-3000:]
    return json.loads(out.decode().strip().splitlines()[-1])


def _assert_from_the_workspace(received: dict, ws: Path) -> None:
    """The listener's calib_rig_msgs (module and every library of it) came from the workspace, none from .install/."""
    ws_install = str((ws / 'install').resolve()) + '/'
    repo_install = str(INSTALL.resolve())
    assert received['module'].startswith(ws_install), received['module']
    libraries = received['libraries']
    assert any('/lib/libcalib_rig_msgs__rosidl_typesupport' in p for p in libraries), libraries
    assert libraries and all(p.startswith(ws_install) for p in libraries), libraries
    assert not any(p.startswith(repo_install) for p in received['sys_path']), received['sys_path']
    for name, value in received['env'].items():
        assert repo_install not in value, (name, value)
    assert ws_install.rstrip('/') in received['env']['AMENT_PREFIX_PATH']


def test_the_workspace_build_receives_error_state_from_the_repository_build(workspace, tmp_path, ros_env,
                                                                             processes):
    processes.start('repo_publisher', _repo_shell(f'python "{SCRIPTS / "publish_custom_messages.py"}"'),
                    env=ros_env, log_path=str(tmp_path / 'publisher.log'))
    log = tmp_path / 'listener.log'
    listener = _start_listener(processes, workspace, ros_env, 'error_state', 30, log)
    received = _received(listener, 60, log)
    _assert_from_the_workspace(received, workspace)
    error_state = received['error_state']  # test/scripts/publish_custom_messages.py's message, field by field
    assert error_state['state'] == pytest.approx([0.001 * i for i in range(12)])
    assert error_state['sigma_len'] == 12 and error_state['covariance_len'] == 144
    assert error_state['covariance_sum'] == sum(range(144))
    assert error_state['innovation'] == pytest.approx([0.1, -0.2, 0.3])
    assert error_state['samples_used'] == 4321 and error_state['information_rank'] == 9
    assert error_state['leg_name'] == 'inverted' and error_state['frame_id'] == 'imu_link'
    assert error_state['stamp'] == [1234, 5678]


def test_the_workspace_build_receives_error_state_from_a_running_cell(workspace, tmp_path, ros_env, ros_domain_id,
                                                                      processes):
    """The cell's short plan, stopped (Ctrl-C, the table brought to rest) once the integrator heard an estimate."""
    namespace = f'/integrator_{ros_domain_id}'
    plan = REPO / 'config' / 'plans' / 'short.yaml'
    log = tmp_path / 'listener.log'
    listener = _start_listener(processes, workspace, ros_env, f'{namespace}/calibration/error_state', 150, log)
    cell_log = tmp_path / 'cell.log'
    cell = processes.start('cell', _repo_shell(f'python -m calib_rig.cell --plan "{plan}" --quiet '
                                               f'--out "{tmp_path / "run"}" --namespace {namespace}'),
                           env=ros_env, cwd=str(REPO), log_path=str(cell_log))
    try:
        received = _received(listener, 180, log)
    finally:
        if cell.alive():
            cell.popen.send_signal(signal.SIGINT)  # the runner stops the table, then ends its nodes by pid
        try:
            cell.popen.wait(timeout=90)
        except subprocess.TimeoutExpired:
            pytest.fail(f'the cell did not stop within 90 s of Ctrl-C:\n{cell_log.read_text()[-3000:]}')
    assert cell.popen.returncode in (130, 0, 11), cell_log.read_text(errors='replace')[-3000:]
    _assert_from_the_workspace(received, workspace)
    assert received['topic'] == f'{namespace}/calibration/error_state'
    error_state = received['error_state']
    first_leg = yaml.safe_load(plan.read_text())['legs'][0]['name']
    assert error_state['leg_name'] == first_leg and error_state['frame_id'] == 'imu_link'
    assert len(error_state['state']) == 12 and error_state['sigma_len'] == 12
    assert error_state['covariance_len'] == 144 and math.isfinite(error_state['covariance_sum'])
    assert error_state['samples_used'] > 0 and 0 < error_state['information_rank'] <= 12
