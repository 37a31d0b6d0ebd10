"""The cell's topic names and message types: one place for the nodes, the replay, the tools and the tests.

No rclpy here, so the pure core, the bag tools and the offline replay can use
the same names as the nodes. Names are relative, so a namespace (``/cell_07``)
holds the whole cell; ``/diagnostics`` is global (REP-107) and the status
name carries the namespace.
"""

from __future__ import annotations

TOPIC_IMU = 'imu/data_raw'
TOPIC_REFERENCE = 'imu/reference'
TOPIC_TABLE = 'table/state'
TOPIC_MOTOR = 'motor/state'
TOPIC_ERROR_STATE = 'calibration/error_state'
TOPIC_RESULT = 'calibration/result'
TOPIC_CONFIG = 'calibration/config'      # the run's configuration document, latched (core.cell_config)
TOPIC_DIAGNOSTICS = '/diagnostics'

IMU_TYPE = 'sensor_msgs/msg/Imu'
TABLE_TYPE = 'calib_rig_msgs/msg/TableState'
MOTOR_TYPE = 'calib_rig_msgs/msg/MotorState'
ERROR_STATE_TYPE = 'calib_rig_msgs/msg/ErrorState'
RESULT_TYPE = 'calib_rig_msgs/msg/CalibrationResult'
CONFIG_TYPE = 'std_msgs/msg/String'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'

# Every topic of the cell with the type it carries: what a complete bag holds.
CELL_TOPIC_TYPES = {
    TOPIC_IMU: IMU_TYPE,
    TOPIC_REFERENCE: IMU_TYPE,
    TOPIC_TABLE: TABLE_TYPE,
    TOPIC_MOTOR: MOTOR_TYPE,
    TOPIC_ERROR_STATE: ERROR_STATE_TYPE,
    TOPIC_RESULT: RESULT_TYPE,
    TOPIC_CONFIG: CONFIG_TYPE,
}

# The calibrated stream (nodes.correction): imu/data_raw with a = M⁻¹ (z + β) applied to
# linear_acceleration and its propagated covariance; not part of a cell run's bag.
TOPIC_IMU_CORRECTED = 'imu/data'
