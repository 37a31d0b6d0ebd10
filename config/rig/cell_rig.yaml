# What the cell knows about its rig, for the estimate (calib_rig/core/rig_model.py). Not the
# simulator's truth (sim_rig.yaml holds the true values the simulated physics uses).
#
# Each tolerance is the half-width a of a rectangular distribution (GUM 4.3.7): the standard
# uncertainty is u = a / sqrt(3). A rig term the run's data determine (sigma 10x below u, with
# the sensor's 12) is estimated, u being its prior; a term they do not determine enters the
# uncertainty budget as a type-B term, sensitivity x u. Every key is required and > 0: a term
# without a tolerance would silently be taken as exactly zero. g is the site's (config/site.yaml).
description: the simulated cell's rig; every number an ASSUMPTION until the real rig is measured
tolerances:
  radius_error_m: 0.001     # the block's radius measured to +-1 mm
  lever_arm_m: 0.001        # each axis's proof mass within +-1 mm of the nominal point, per component (sensor frame)
  time_offset_s: 0.005      # IMU and encoder stamps agree to +-5 ms
  clock_error_ppm: 100.0    # the IMU's crystal within +-100 ppm
  block_angle_rad: 0.0005   # the block's faces within +-0.5 mrad (0.03 deg) of nominal, about each block axis
  tilt_rad: 0.0015          # the spin axis within 1.5 mrad of vertical, per component (the thesis measured up to 0.0015 rad)
  encoder_rate: 1.0e-4      # the encoder's angle scale within +-1e-4 (its integral nonlinearity, taken as a scale error)
