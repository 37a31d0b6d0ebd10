import ast
from pathlib import Path

CORE = Path(__file__).resolve().parents[2] / 'calib_rig' / 'core'


def test_core_never_imports_rclpy():
    for path in CORE.glob('*.py'):
        tree = ast.parse(path.read_text())
        for node in ast.walk(tree):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module:
                names = [node.module]
            assert not any(n.split('.')[0] in ('rclpy', 'rosidl_runtime_py') for n in names), path
