# The site of the simulated cell: the simulated lab, as if surveyed with an absolute gravimeter
# (calib_rig/core/site.py). The runner's default --site in simulation only; on hardware the default is
# config/site.yaml (unsurveyed) until the operator gives the site's own numbers.
# The simulator's true g is config/rig/sim_rig.yaml's site.gravity_mps2 (standard gravity); a --rig
# file with another g is a different place and needs its own --site.
description: the simulated lab, surveyed (config/rig/sim_rig.yaml's site)
gravity_mps2: 9.80665
gravity_uncertainty_mps2: 0.0005
