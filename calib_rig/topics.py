"""The cell's topic names and message types: one place for the nodes, the replay, the tools and the tests.

No rclpy here, so the pure core, the bag tools and the offline replay can use
the same names as the nodes. Names are relative, so a namespace (``/cell_07``)
holds the whole cell; ``/diagnostics`` is global (REP-107) and the status
name carries the namespace; ``/tf_static`` is global too (tf2's), its frames
the cell's parameters.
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
TOPIC_TF_STATIC = '/tf_static'   # global, like tf2's own: table -> imu_link (nodes.reference_model)

IMU_TYPE = 'sensor_msgs/msg/Imu'
TABLE_TYPE = 'calib_rig_msgs/msg/TableState'
MOTOR_TYPE = 'calib_rig_msgs/msg/MotorState'
ERROR_STATE_TYPE = 'calib_rig_msgs/msg/ErrorState'
RESULT_TYPE = 'calib_rig_msgs/msg/CalibrationResult'
CONFIG_TYPE = 'std_msgs/msg/String'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
TF_TYPE = 'tf2_msgs/msg/TFMessage'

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

# A cell with several sensors: each sensor's nodes run in the namespace <cell>/<sensor id>, so its
# streams and result are these names under it; the table's (table/state, motor/state) stay the cell's.
SENSOR_TOPICS = (TOPIC_IMU, TOPIC_IMU_CORRECTED, TOPIC_REFERENCE, TOPIC_ERROR_STATE, TOPIC_RESULT, TOPIC_CONFIG)


def sensor_topic(topic: str, sensor: str = '') -> str:
    """Sensor ``sensor``'s ``topic`` relative to the cell (``sensor_2/imu/data_raw``); ``topic`` without one."""
    return f'{sensor}/{topic}' if sensor else topic

# What the gateway (nodes.gateway) republishes, read-only, from the cell's private domain onto the
# factory domain: (topic, type, QoS kind). The QoS kinds are nodes.common's profiles:
# 'sensor' = SENSOR_QOS (best effort), 'reliable' = RELIABLE_QOS, 'latched' = LATCHED_QOS
# (reliable, transient local: a late subscriber still gets the last result; for /tf_static it is tf2's
# static QoS, depth 1). calibration/config is left out on purpose: it names the run's files and ports,
# which the factory network does not need.
GATEWAY_TOPICS: tuple[tuple[str, str, str], ...] = (
    (TOPIC_IMU, IMU_TYPE, 'sensor'),
    (TOPIC_IMU_CORRECTED, IMU_TYPE, 'sensor'),   # nodes.correction's stream, when the cell runs it
    (TOPIC_REFERENCE, IMU_TYPE, 'sensor'),
    (TOPIC_TABLE, TABLE_TYPE, 'sensor'),
    (TOPIC_MOTOR, MOTOR_TYPE, 'reliable'),
    (TOPIC_ERROR_STATE, ERROR_STATE_TYPE, 'reliable'),
    (TOPIC_RESULT, RESULT_TYPE, 'latched'),
    (TOPIC_DIAGNOSTICS, DIAGNOSTICS_TYPE, 'reliable'),
    (TOPIC_TF_STATIC, TF_TYPE, 'latched'),
)

# Forwarded only where their type is importable: tf2_msgs is not among the pip wheels (scripts/setup.sh
# builds its TFMessage, third_party/tf2_msgs/, where no real one is importable). Without it the gateway
# leaves the topic out and says so; every other topic's type missing is a startup error.
GATEWAY_OPTIONAL_TOPICS: frozenset[str] = frozenset({TOPIC_TF_STATIC})


def gateway_topics(sensor_ids: tuple[str, ...] = ()) -> tuple[tuple[str, str, str], ...]:
    """GATEWAY_TOPICS of a cell with these sensors: each sensor's streams and result under its id."""
    if not sensor_ids:
        return GATEWAY_TOPICS
    return tuple((sensor_topic(topic, sensor_id), kind, qos)
                 for topic, kind, qos in GATEWAY_TOPICS
                 for sensor_id in (sensor_ids if topic in SENSOR_TOPICS else ('',)))
