# Turntable state from the absolute encoder (M-method, thesis eq. 3.1-3.3).

# stamp: the encoder sample time; frame_id: the table frame
std_msgs/Header header
# encoder decoder's sample counter, unwrapped (count)
uint64 sample_counter
# absolute table angle, 0..2*pi (rad)
float64 angle_rad
# angular velocity, positive counter-clockwise seen from above (rad/s)
float64 omega_rad_s
# angular acceleration (rad/s^2)
float64 alpha_rad_s2
# velocity resolution Q_v = 2 pi / (P T_s) of the estimate (rad/s)
float64 omega_resolution_rad_s
