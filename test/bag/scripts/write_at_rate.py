"""Write Imu samples into a bag at a fixed rate until killed; report what reached the file.

After every flush prints 'on_disk N' (N samples handed to the file). Sample i
is stamped T0_NS + i * period and carries a seeded acceleration, so a test can
check what a recovery returns. Usage: write_at_rate.py BAG RATE_HZ SEED CHUNK_SIZE_BYTES FLUSH_PERIOD_S
"""

import sys
import time

import numpy as np

from calib_rig.bag.qos import SENSOR_DATA
from calib_rig.bag.typestore import cell_typestore
from calib_rig.bag.writer import BagWriter

T0_NS = 1_700_000_000_000_000_000
TOPIC = '/cell_test/imu/data_raw'


def imu_cdr(typestore, i, acceleration):
    types = typestore.types
    header = types['std_msgs/msg/Header'](types['builtin_interfaces/msg/Time'](i, 0), 'imu_link')
    vector = types['geometry_msgs/msg/Vector3']
    msg = types['sensor_msgs/msg/Imu'](
        header, types['geometry_msgs/msg/Quaternion'](0.0, 0.0, 0.0, 1.0), np.zeros(9), vector(0.0, 0.0, 0.0),
        np.zeros(9), vector(*map(float, acceleration)), np.zeros(9))
    return typestore.serialize_cdr(msg, 'sensor_msgs/msg/Imu')


def main():
    path, rate_hz, seed = sys.argv[1], float(sys.argv[2]), int(sys.argv[3])
    chunk_size, flush_period_s = int(sys.argv[4]), float(sys.argv[5])
    typestore = cell_typestore()
    rng = np.random.default_rng(seed)
    period_ns = int(round(1e9 / rate_hz))
    writer = BagWriter(path, chunk_size_bytes=chunk_size, flush_period_s=flush_period_s)
    writer.add_topic(TOPIC, 'sensor_msgs/msg/Imu', offered_qos=[SENSOR_DATA])
    start, on_disk, i = time.monotonic(), 0, 0
    while True:  # until SIGKILL: never closed on purpose
        writer.write(TOPIC, T0_NS + i * period_ns, imu_cdr(typestore, i, rng.normal(0, 1, 3)))
        i += 1
        if writer.messages_on_disk != on_disk:
            on_disk = writer.messages_on_disk
            print(f'on_disk {on_disk}', flush=True)
        delay = start + i / rate_hz - time.monotonic()
        if delay > 0:
            time.sleep(delay)


if __name__ == '__main__':
    main()
