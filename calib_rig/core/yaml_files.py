"""Reading the cell's YAML files with one clear error for a missing or broken file."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from calib_rig.core.errors import ParameterFileError


def parse_yaml_text(text: str, *, source: str, what: str, error: type[Exception] = ParameterFileError) -> Any:
    """The parsed document of ``text``; ``error`` naming ``source`` when it is not YAML."""
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f'{source}: {what} is not valid YAML ({" ".join(str(exc).split())})') from None


def read_text_file(path: str | Path, *, what: str, error: type[Exception] = ParameterFileError) -> str:
    """The file's text; ``error`` naming the file and ``what`` it should be when it cannot be read."""
    path = Path(path)
    try:
        return path.read_text()
    except FileNotFoundError:
        raise error(f'{path}: {what} not found') from None
    except IsADirectoryError:
        raise error(f'{path}: is a folder, not a {what}') from None
    except UnicodeDecodeError:
        raise error(f'{path}: not a text file, so not a {what}') from None
    except OSError as exc:
        raise error(f'{path}: cannot read the {what} ({exc.strerror})') from None


def load_yaml_file(path: str | Path, *, what: str, error: type[Exception] = ParameterFileError) -> Any:
    """The parsed document; ``error`` naming the file and ``what`` it should be when it cannot be read."""
    path = Path(path)
    text = read_text_file(path, what=what, error=error)
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise error(f'{path}: not valid YAML ({" ".join(str(exc).split())})') from None
