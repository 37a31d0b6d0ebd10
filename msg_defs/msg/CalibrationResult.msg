# The final result of a calibration run (published once, reliable + transient-local).
#
# Parameters in the order and with the names of ErrorState and calibration.yaml:
# misalign_xy misalign_xz misalign_yx misalign_yz misalign_zx misalign_zy (rad),
# scale_x scale_y scale_z (1), bias_x bias_y bias_z (m/s^2).
# Sign convention (eq. 2.57): z_i = scale_i a_i + misalign_ij a_j + misalign_ik a_k - bias_i + v_i
# A parameter that the run could not determine has observable = false and
# value = sigma = NaN: it is never reported as a number.

uint8 VERDICT_PASS = 0
uint8 VERDICT_FAIL = 1
uint8 VERDICT_INCONCLUSIVE = 2
uint8 VERDICT_NOT_OBSERVABLE = 3

# stamp: when the result was computed; frame_id: the sensor frame
std_msgs/Header header

# identity of the run: run folder name, plan name, sensor spec name
string run_id
string plan_name
string sensor_spec

string[12] parameter_names
# estimate, units per parameter (see above); NaN when not observable
float64[12] value
# 1-sigma of each estimate, same units; NaN when not observable
float64[12] sigma
bool[12] observable
# per-parameter verdict against the sensor specification, VERDICT_* above
uint8[12] verdict

# PASS only if all 12 parameters are observable and pass
uint8 overall_verdict
# rank (0..12) and 2-norm condition number of the information matrix
uint8 information_rank
float64 condition_number
# measurement pairs used and rejected (count)
uint64 samples_used
uint64 samples_rejected
# data span that went into the estimate (s)
float64 duration_s
# human-readable summary, e.g. which extra mounting would determine what is missing
string summary
