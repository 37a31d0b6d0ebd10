# The site of the cell: its local gravity (calib_rig/core/site.py). Give a measured g with its standard
# uncertainty, or latitude and height (WGS 84 normal gravity, +-0.0005 m/s^2 for local anomalies).
# Shipped: the standard value, with the whole Earth's spread (9.780 ... 9.832 m/s^2) as its standard
# uncertainty. Replace it with the site's own numbers: it is a type-B term of every result.
description: site not surveyed; standard gravity with the spread over the Earth
gravity_mps2: 9.80665
gravity_uncertainty_mps2: 0.026
