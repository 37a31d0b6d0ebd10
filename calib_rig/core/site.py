"""The site: local gravity, where g enters the cell (the reference, the rest holds, the speed limit).

g varies from 9.780 to 9.832 m/s² over the Earth (0.26 %), so the standard 9.80665 is not a site's g.
A site file (``config/site.yaml``, ``--site``) gives either

- a measured value with its standard uncertainty::

      gravity_mps2: 9.80940
      gravity_uncertainty_mps2: 0.00002      # from the survey

- or latitude and height, from which the WGS 84 normal gravity (Somigliana's closed formula) and
  the free-air gradient give g; local anomalies (mountains, geology) stay unknown and are stated
  as a standard uncertainty of 0.0005 m/s² (50 mGal, a generous bound away from high mountains)::

      latitude_deg: 48.137
      height_m: 520.0

      g(φ, h) = g_e (1 + k sin²φ) / √(1 − e² sin²φ) − 3.086e-6 h
      g_e = 9.7803253359 m/s², k = 0.00193185265241, e² = 0.00669437999013 (WGS 84)

A file with neither is refused, naming the file and the keys it needs. The shipped file states the
standard value with the whole Earth's spread as its uncertainty (0.026 m/s²): honest for a site nobody
has measured, and a reason to measure it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from calib_rig.core.errors import ParameterFileError
from calib_rig.core.yaml_files import load_yaml_file, parse_yaml_text

# WGS 84 (NIMA TR8350.2): equatorial normal gravity, Somigliana's constant, first eccentricity squared.
WGS84_GRAVITY_EQUATOR_MPS2 = 9.7803253359
WGS84_SOMIGLIANA_K = 0.00193185265241
WGS84_E2 = 0.00669437999013
FREE_AIR_GRADIENT_MPS2_PER_M = 3.086e-6
NORMAL_GRAVITY_UNCERTAINTY_MPS2 = 5e-4   # local anomaly, stated (module doc)


@dataclass(frozen=True, kw_only=True)
class Site:
    gravity_mps2: float
    gravity_uncertainty_mps2: float       # standard uncertainty (1σ), a type-B term in the budget
    how: str                              # 'measured' or 'normal gravity (WGS 84) at φ, h'
    source: str = '<memory>'


def normal_gravity_mps2(*, latitude_deg: float, height_m: float) -> float:
    """WGS 84 normal gravity at latitude φ on the ellipsoid, minus the free-air gradient × height."""
    s2 = math.sin(math.radians(latitude_deg)) ** 2
    g0 = WGS84_GRAVITY_EQUATOR_MPS2 * (1.0 + WGS84_SOMIGLIANA_K * s2) / math.sqrt(1.0 - WGS84_E2 * s2)
    return g0 - FREE_AIR_GRADIENT_MPS2_PER_M * height_m


def _number(document: Mapping[str, Any], key: str, *, source: str) -> float:
    value = document[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise ParameterFileError(f'{source}: {key} is {value!r}; expected a finite number')
    return float(value)


def site_from_mapping(document: Any, *, source: str) -> Site:
    if not isinstance(document, Mapping):
        raise ParameterFileError(f'{source}: the site is {type(document).__name__}; expected a mapping with '
                                 'gravity_mps2 and gravity_uncertainty_mps2, or latitude_deg and height_m')
    known = {'description', 'gravity_mps2', 'gravity_uncertainty_mps2', 'latitude_deg', 'height_m'}
    unknown = sorted(set(document) - known, key=str)
    if unknown:
        raise ParameterFileError(f'{source}: unknown key {unknown[0]}; expected {sorted(known)}')
    measured = {'gravity_mps2', 'gravity_uncertainty_mps2'} & set(document)
    located = {'latitude_deg', 'height_m'} & set(document)
    if measured and located:
        raise ParameterFileError(f'{source}: give gravity_mps2 (measured) or latitude_deg and height_m, not both')
    if measured:
        missing = sorted({'gravity_mps2', 'gravity_uncertainty_mps2'} - measured)
        if missing:
            raise ParameterFileError(f'{source}: missing key {missing[0]} (a measured g needs its uncertainty)')
        g = _number(document, 'gravity_mps2', source=source)
        u = _number(document, 'gravity_uncertainty_mps2', source=source)
        if not 9.7 <= g <= 9.9:
            raise ParameterFileError(f'{source}: gravity_mps2 = {g:g} m/s² is not a value on the Earth (9.78 … 9.84)')
        if u < 0:
            raise ParameterFileError(f'{source}: gravity_uncertainty_mps2 = {u:g} is negative')
        return Site(gravity_mps2=g, gravity_uncertainty_mps2=u, how='measured', source=source)
    if located:
        missing = sorted({'latitude_deg', 'height_m'} - located)
        if missing:
            raise ParameterFileError(f'{source}: missing key {missing[0]} (normal gravity needs latitude and height)')
        latitude = _number(document, 'latitude_deg', source=source)
        height = _number(document, 'height_m', source=source)
        if not -90.0 <= latitude <= 90.0:
            raise ParameterFileError(f'{source}: latitude_deg = {latitude:g} is outside −90 … 90')
        if not -500.0 <= height <= 9000.0:
            raise ParameterFileError(f'{source}: height_m = {height:g} is outside −500 … 9000 m')
        return Site(gravity_mps2=normal_gravity_mps2(latitude_deg=latitude, height_m=height),
                    gravity_uncertainty_mps2=NORMAL_GRAVITY_UNCERTAINTY_MPS2,
                    how=f'normal gravity (WGS 84) at latitude {latitude:g}°, height {height:g} m', source=source)
    raise ParameterFileError(f'{source}: no local gravity: give gravity_mps2 and gravity_uncertainty_mps2 '
                             '(measured) or latitude_deg and height_m (normal gravity)')


def load_site(path: str | Path) -> Site:
    """A site file (module doc); ParameterFileError naming the file and the key when it is not one."""
    return site_from_mapping(load_yaml_file(path, what='site file'), source=str(path))


def parse_site(text: str, *, source: str) -> Site:
    """A site file's text (a recorded copy); ParameterFileError naming ``source`` and the key."""
    return site_from_mapping(parse_yaml_text(text, source=source, what='site file'), source=source)
