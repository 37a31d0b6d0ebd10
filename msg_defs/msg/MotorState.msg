# Motor command node: what the test plan asks, what the speed controller reports.

uint8 STATE_IDLE = 0
uint8 STATE_RUNNING = 1
uint8 STATE_REMOUNT = 2
uint8 STATE_DONE = 3
uint8 STATE_FAULT = 4

std_msgs/Header header
# STATE_* above
uint8 state
# 0-based index and name of the current mounting leg
uint32 leg_index
string leg_name
# seconds since the start of the plan (s)
float64 plan_time_s
# speed the plan asks for now, and the controller's ramped setpoint (rad/s)
float64 omega_command_rad_s
float64 omega_setpoint_rad_s
# speed and motor current the controller reports (rad/s, A)
float64 omega_reported_rad_s
float64 current_a
bool enabled
# the largest safe table speed in force (rad/s)
float64 omega_limit_rad_s
# why the node is in STATE_FAULT (empty otherwise)
string fault_reason
# the table's speed as the encoder measures it (rad/s): the interlock's second channel
float64 omega_encoder_rad_s
# true while the table is at rest and the plan waits for the operator to confirm a remount
# (at the runner's terminal; never by a message)
bool awaiting_remount
