"""setup.py's console scripts: one per node and one for the cell runner, each resolving to a callable main."""

import ast
import importlib
import inspect
import sysconfig
from pathlib import Path

import pytest

SETUP = Path(__file__).resolve().parents[1] / 'setup.py'

EXPECTED = {
    'calib_rig_cell': 'calib_rig.cell.runner:main',
    'calib_rig_imu_driver': 'calib_rig.nodes.imu_driver:main',
    'calib_rig_encoder': 'calib_rig.nodes.encoder:main',
    'calib_rig_reference_model': 'calib_rig.nodes.reference_model:main',
    'calib_rig_motor_command': 'calib_rig.nodes.motor_command:main',
    'calib_rig_estimator': 'calib_rig.nodes.estimator:main',
    'calib_rig_recorder': 'calib_rig.nodes.recorder:main',
    'calib_rig_player': 'calib_rig.nodes.player:main',
    'calib_rig_correction': 'calib_rig.nodes.correction:main',
    'calib_rig_gateway': 'calib_rig.nodes.gateway:main',
}


def _console_scripts() -> dict[str, str]:
    """The console_scripts list of setup.py, read without running setup()."""
    tree = ast.parse(SETUP.read_text())
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values):
                if isinstance(key, ast.Constant) and key.value == 'console_scripts':
                    entries = ast.literal_eval(value)
                    return dict((part.strip() for part in entry.split('=', 1)) for entry in entries)
    raise AssertionError('setup.py has no console_scripts')


def test_every_node_and_the_runner_has_a_console_script():
    assert _console_scripts() == EXPECTED


@pytest.mark.parametrize('name', sorted(EXPECTED))
def test_each_entry_point_resolves_to_a_callable_main(name):
    module_name, attribute = _console_scripts()[name].split(':')
    function = getattr(importlib.import_module(module_name), attribute)
    assert callable(function)
    # A console script calls it with no arguments (the command line comes from sys.argv).
    parameters = inspect.signature(function).parameters.values()
    assert all(p.default is not inspect.Parameter.empty or p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
               for p in parameters), name


def test_the_installed_scripts_are_there():
    """After scripts/setup.sh (which reinstalls calib_rig when setup.py changes) each script is on PATH."""
    scripts = Path(sysconfig.get_path('scripts'))
    if not (scripts / 'calib_rig_recorder').exists():
        pytest.skip(f'calib_rig is not installed into {scripts} (run scripts/setup.sh)')
    missing = [name for name in EXPECTED if not (scripts / name).exists()]
    assert not missing, f'not installed: {missing}; run scripts/setup.sh'
