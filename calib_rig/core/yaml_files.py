"""Reading the cell's YAML files with one clear error for a missing or broken file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from calib_rig.core.errors import ParameterFileError


def load_yaml_file(path: str | Path, *, what: str, error: type[Exception] = ParameterFileError) -> Any:
    """The parsed document; ``error`` naming the file and ``what`` it should be when it cannot be read."""
    path = Path(path)
    try:
        return yaml.safe_load(path.read_text())
    except FileNotFoundError:
        raise error(f'{path}: {what} not found') from None
    except IsADirectoryError:
        raise error(f'{path}: is a folder, not a {what}') from None
    except UnicodeDecodeError:
        raise error(f'{path}: not a text file, so not a {what}') from None
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML ({" ".join(str(exc).split())})') from None
