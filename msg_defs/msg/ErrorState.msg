# The 12-state error estimate of the calibration cell while a run is going.
#
# State order is the thesis's eq. 2.55 and the calibration.yaml names:
#   index  name          unit
#   0      misalign_xy   rad
#   1      misalign_xz   rad
#   2      misalign_yx   rad
#   3      misalign_yz   rad
#   4      misalign_zx   rad
#   5      misalign_zy   rad
#   6      scale_x       1 (nominal 1)
#   7      scale_y       1
#   8      scale_z       1
#   9      bias_x        m/s^2
#   10     bias_y        m/s^2
#   11     bias_z        m/s^2
# Sign convention (eq. 2.57): z_i = scale_i a_i + misalign_ij a_j + misalign_ik a_k - bias_i + v_i

uint8 MISALIGN_XY = 0
uint8 MISALIGN_XZ = 1
uint8 MISALIGN_YX = 2
uint8 MISALIGN_YZ = 3
uint8 MISALIGN_ZX = 4
uint8 MISALIGN_ZY = 5
uint8 SCALE_X = 6
uint8 SCALE_Y = 7
uint8 SCALE_Z = 8
uint8 BIAS_X = 9
uint8 BIAS_Y = 10
uint8 BIAS_Z = 11

# stamp: the IMU sample time of the last measurement folded in; frame_id: the sensor frame
std_msgs/Header header

# estimate, units per the table above
float64[12] state
# 1-sigma of each state (sqrt of the covariance diagonal), same units as state
float64[12] sigma
# full 12x12 covariance, row-major, units are products of the state units
float64[144] covariance
# z - H x_prior of the last update, sensor frame x y z, m/s^2
float64[3] innovation
# H P_prior H^T + R of the last update, 3x3 row-major, (m/s^2)^2
float64[9] innovation_covariance
# measurement pairs folded into the estimate so far (count)
uint64 samples_used
# pairs counted and skipped: no time match, out of order, saturated (count)
uint64 samples_rejected
# rank of the information matrix accumulated so far (0..12)
uint8 information_rank
# 0-based index and name of the current mounting leg of the test plan
uint32 leg_index
string leg_name
