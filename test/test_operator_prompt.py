"""The runner's remount prompt says everything the person at the cell must do (issue 11: a turned leg)."""

from __future__ import annotations

from types import SimpleNamespace

from calib_rig.cell.runner import _mounting_text
from calib_rig.core.plan import Leg, parse_plan

PLAN = '''
name: two_ways
description: the same mounting with the sensor placed in the block both ways
radius_m: 0.45
remount_s: 5.0
legs:
  - name: upright
    mounting: {phi_deg: 45.0, psi_deg: -35.26, theta_deg: 0.0}
    profile:
      - {hold_s: 2.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 5.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
  - name: upright_turned
    sensor_turned_180: true
    mounting: {phi_deg: 45.0, psi_deg: -35.26, theta_deg: 0.0}
    profile:
      - {hold_s: 2.0, omega_rad_s: 0.0}
      - {ramp_to_rad_s: 5.0, alpha_rad_s2: 1.0}
      - {ramp_to_rad_s: 0.0, alpha_rad_s2: 1.0}
'''


def test_the_prompt_names_the_mounting_and_a_turned_sensor():
    plan = parse_plan(PLAN, source='<test>')
    assert isinstance(plan.legs[1], Leg) and plan.legs[1].sensor_turned_180
    config = SimpleNamespace(plan=plan)
    first, turned = _mounting_text(config, 0), _mounting_text(config, 1)
    assert first == 'leg 1/2 (upright): φ 45°, ψ -35.26°, θ 0°'
    assert turned == ("leg 2/2 (upright_turned): φ 45°, ψ -35.26°, θ 0°, the sensor turned 180° in the block "
                      "about the block's normal (its z axis)")
