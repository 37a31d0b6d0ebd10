"""The operator's cell runner: what ros2 launch would have done, plus the progress line.

Starts the simulated rig (or uses the real ports of the configuration), the
recorder first so the bag holds everything, then every node of the cell with
the cell's parameter file, all under one namespace; shows one updating
progress line; and ends the run:

- plan complete and the calibration result latched → stop everything, exit 0;
- a node dies, the interlock faults, or Ctrl-C → command the table to stop
  first, then end every process by its pid (the recorder last, so the bag is
  closed with the end of the run in it), exit non-zero naming what failed.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from datetime import datetime
from pathlib import Path

import rclpy
import yaml
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from calib_rig.core.cell_params import motor_limits
from calib_rig.core.errors import CalibRigError
from calib_rig.core.parameters import load_truth
from calib_rig.core.plan import load_plan_for_sensor
from calib_rig.process import ProcessGroup, stop_process
from calib_rig_msgs.msg import CalibrationResult, ErrorState, MotorState
from calib_rig.nodes.common import (LATCHED_QOS, RELIABLE_QOS, TOPIC_ERROR_STATE, TOPIC_IMU, TOPIC_MOTOR,
                                    TOPIC_REFERENCE, TOPIC_RESULT)

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
DEFAULTS = {
    'plan': CONFIG / 'plans' / 'default.yaml',
    'truth': CONFIG / 'truth' / 'default.yaml',
    'params': CONFIG / 'cell.yaml',
    'rig': CONFIG / 'rig' / 'sim_rig.yaml',
    'sensor': CONFIG / 'sensors' / 'adis16400.yaml',
}
# Start order: recorder first (it must hear everything), the motor node last (it moves the table).
NODE_MODULES = (
    ('recorder', 'calib_rig.nodes.recorder'),
    ('estimator', 'calib_rig.nodes.estimator'),
    ('reference_model', 'calib_rig.nodes.reference_model'),
    ('imu_driver', 'calib_rig.nodes.imu_driver'),
    ('encoder', 'calib_rig.nodes.encoder'),
    ('motor_command', 'calib_rig.nodes.motor_command'),
)
STATE_NAMES = {MotorState.STATE_IDLE: 'idle', MotorState.STATE_RUNNING: 'running',
               MotorState.STATE_REMOUNT: 'remount', MotorState.STATE_DONE: 'done',
               MotorState.STATE_FAULT: 'FAULT'}


class RunFailed(Exception):
    """The run ended without a calibration; the message says why."""


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='run_cell.sh', description='Run the calibration cell: simulated by default, real ports when '
                                        'the configuration names them.')
    parser.add_argument('--plan', type=Path, default=DEFAULTS['plan'], help='test plan (config/plans/*.yaml)')
    parser.add_argument('--truth', type=Path, default=DEFAULTS['truth'],
                        help='simulation only: the injected sensor errors and noise')
    parser.add_argument('--seed', type=int, default=1, help='simulation only: random seed')
    parser.add_argument('--namespace', default='cell', help='ROS namespace of the whole cell (default: cell)')
    parser.add_argument('--out', type=Path, default=None, help='run folder (default: runs/<time stamp>)')
    parser.add_argument('--params', type=Path, default=DEFAULTS['params'], help='ROS parameter file of the nodes')
    parser.add_argument('--rig-config', type=Path, default=DEFAULTS['rig'], help='simulation only: rig parameters')
    parser.add_argument('--sensor-spec', type=Path, default=DEFAULTS['sensor'], help='sensor specification')
    parser.add_argument('--imu-rate-hz', type=float, default=None, help='IMU rate, Hz (default: the parameter file)')
    parser.add_argument('--ports', type=Path, default=None,
                        help='hardware: YAML naming the real ports (motor, encoder, imu); no simulator then')
    parser.add_argument('--timeout-s', type=float, default=None,
                        help='give up after this long (default: plan duration + 120 s)')
    parser.add_argument('--bag-version', type=int, choices=(8, 9), default=None,
                        help='rosbag2 metadata version of the bag: 9 (Jazzy; default: the parameter file) '
                             'or 8 (for consumers on older ROS 2)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    return parser.parse_args(argv)


class CellMonitor(Node):
    """Listens to the cell for the progress line and for the end of the run."""

    def __init__(self, namespace: str, *, progress: bool = True):
        super().__init__('cell_monitor', namespace=namespace)
        self.motor: MotorState | None = None
        self.error_state: ErrorState | None = None
        self.result: CalibrationResult | None = None
        self.create_subscription(MotorState, TOPIC_MOTOR, self._on_motor, RELIABLE_QOS)
        # Only the progress line reads ErrorState, a few times a second, while it comes with every
        # n-th update (819 Hz with n = 1): bytes only, deserialised when shown, and none with --quiet.
        self._error_state_cdr: bytes | None = None
        if progress:
            self.create_subscription(ErrorState, TOPIC_ERROR_STATE, self._on_error_state, RELIABLE_QOS, raw=True)
        self.create_subscription(CalibrationResult, TOPIC_RESULT, self._on_result, LATCHED_QOS)
        self.stop_client = self.create_client(Trigger, 'motor/stop')

    def _on_motor(self, msg):
        self.motor = msg

    def _on_error_state(self, data: bytes):
        self._error_state_cdr = data

    def _on_result(self, msg):
        self.result = msg

    def request_stop(self, timeout_s: float = 2.0) -> bool:
        """Ask the motor node to stop the table; True when it answered."""
        if not self.stop_client.wait_for_service(timeout_sec=min(timeout_s, 0.5)):
            return False
        future = self.stop_client.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(self, future, timeout_sec=timeout_s)
        return future.done() and future.result() is not None

    def progress_line(self, n_legs: int) -> str:
        motor = self.motor
        if motor is None:
            return 'waiting for the motor command node...'
        text = (f'leg {motor.leg_index + 1}/{n_legs} {motor.leg_name:<12.12} {STATE_NAMES.get(motor.state, "?"):<7} '
                f't={motor.plan_time_s:6.1f} s  ω={motor.omega_reported_rad_s:+7.3f} rad/s')
        if self._error_state_cdr is not None:
            self.error_state = deserialize_message(self._error_state_cdr, ErrorState)
            self._error_state_cdr = None
        est = self.error_state
        if est is not None:
            worst = max(range(12), key=lambda i: est.sigma[i] / _SIGMA_SCALE[i])
            undetermined = '' if est.information_rank == 12 else f' ({12 - est.information_rank} not observable)'
            text += (f'  n={est.samples_used:<7d} rank {est.information_rank:2d}{undetermined}  '
                     f'largest σ {est.sigma[worst] / _SIGMA_SCALE[worst]:.2g}×tol ({_NAMES[worst]})')
        return text


# Tolerances of the ADIS16400 spec (Table 4.2) to put σ of different units on one scale.
_NAMES = ('misalign_xy', 'misalign_xz', 'misalign_yx', 'misalign_yz', 'misalign_zx', 'misalign_zy',
          'scale_x', 'scale_y', 'scale_z', 'bias_x', 'bias_y', 'bias_z')
_SIGMA_SCALE = (0.0034,) * 6 + (0.01,) * 3 + (0.05 * 9.80665,) * 3


def _check_file(path: Path, what: str) -> Path:
    if not path.is_file():
        raise RunFailed(f'{what} not found: {path}')
    return path.resolve()


def _check_plan(plan_file: Path, params_file: Path):
    """The motor node refuses an unsafe plan too; refusing it here means nothing is even started."""
    limits = motor_limits(params_file)
    return load_plan_for_sensor(plan_file, sensor_range_mps2=limits.sensor_range_mps2,
                                table_rating_rad_s=limits.table_rating_rad_s,
                                max_alpha_rad_s2=limits.max_alpha_rad_s2, range_margin=limits.range_margin)


def _check_ports(ports: dict, source: Path) -> None:
    missing = [k for k in ('motor', 'encoder', 'imu') if not ports.get(k)]
    if missing:
        raise RunFailed(f'{source}: no port named for {", ".join(missing)}')
    for device, url in ports.items():
        # A device path must exist; a pyserial URL (socket://, rfc2217://...) is the driver's to open.
        if device in ('motor', 'encoder', 'imu') and '://' not in str(url) and not os.path.exists(str(url)):
            raise RunFailed(f'{source}: {device} port {url} does not exist')


def _make_run_folder(out: Path | None) -> Path:
    run_dir = out if out is not None else REPO / 'runs' / datetime.now().strftime('%Y%m%d-%H%M%S')
    if run_dir.exists() and any(run_dir.iterdir()):
        raise RunFailed(f'run folder {run_dir} exists and is not empty: choose another --out')
    (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
    return run_dir.resolve()


def _wait_for_ports(ports_file: Path, sim, timeout_s: float = 20.0) -> dict:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not sim.alive():
            raise RunFailed(f'the simulator exited with status {sim.popen.returncode} before serving its ports; '
                            f'see {sim.log_path}')
        if ports_file.is_file():
            return yaml.safe_load(ports_file.read_text())
        time.sleep(0.05)
    raise RunFailed(f'the simulator did not write {ports_file} within {timeout_s} s')


def _node_args(args, run_dir: Path, ports: dict, simulated: bool) -> dict[str, list[str]]:
    """Per node: the -p overrides that only this run knows (ports, files, run folder)."""
    common = [f'plan_file:={args.plan}']
    per_node = {
        'recorder': [f'output_dir:={run_dir / "bag"}'],
        'estimator': common + [f'output_dir:={run_dir}', f'sensor_spec_file:={args.sensor_spec}',
                               f'run_id:={run_dir.name}']
                     + ([f'truth_file:={args.truth}'] if simulated else []),
        'reference_model': common,
        'imu_driver': [f'port:={ports["imu"]}'],
        'encoder': [f'port:={ports["encoder"]}'],
        'motor_command': common + [f'port:={ports["motor"]}',
                                   f'sim_control_port:={ports.get("control", "") if simulated else ""}'],
    }
    if getattr(args, 'bag_version', None) is not None:
        per_node['recorder'].append(f'bag_version:={args.bag_version}')
    if args.imu_rate_hz is not None:
        per_node['imu_driver'].append(f'sample_rate_hz:={args.imu_rate_hz}')
        per_node['estimator'].append(f'imu_rate_hz:={args.imu_rate_hz}')
    return per_node


def run(args) -> int:
    simulated = args.ports is None
    plan_file = _check_file(args.plan, 'plan file')
    args.plan = plan_file
    args.params = _check_file(args.params, 'parameter file')
    args.sensor_spec = _check_file(args.sensor_spec, 'sensor spec file')
    if simulated:
        args.truth = _check_file(args.truth, 'truth file')
        load_truth(args.truth)
        args.rig_config = _check_file(args.rig_config, 'rig config')
    else:
        args.ports = _check_file(args.ports, 'ports file')
        _check_ports(yaml.safe_load(args.ports.read_text()) or {}, args.ports)
    plan = _check_plan(plan_file, args.params)
    run_dir = _make_run_folder(args.out)
    logs = run_dir / 'logs'
    namespace = '/' + args.namespace.strip('/')
    group = ProcessGroup()
    env = dict(os.environ)
    env['PYTHONUNBUFFERED'] = '1'
    monitor = None
    interrupted = []

    def on_signal(signum, _frame):
        interrupted.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if simulated:
            ports_file = run_dir / 'sim_ports.yaml'
            sim_argv = [sys.executable, '-m', 'calib_rig.sim', '--truth', str(args.truth), '--seed', str(args.seed),
                        '--config', str(args.rig_config), '--ports-file', str(ports_file)]
            if args.imu_rate_hz is not None:
                sim_argv += ['--imu-rate-hz', str(args.imu_rate_hz)]
            sim = group.start('simulator', sim_argv, env=env, log_path=str(logs / 'simulator.log'))
            ports = _wait_for_ports(ports_file, sim)
        else:
            ports = yaml.safe_load(args.ports.read_text()) or {}
        overrides = _node_args(args, run_dir, ports, simulated)
        rclpy.init(args=None, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        monitor = CellMonitor(namespace, progress=not args.quiet)
        for name, module in NODE_MODULES:
            if name == 'motor_command':
                # The table moves only once the estimator and the recorder listen to the streams:
                # an estimator still starting when the plan starts would miss its first pairs.
                _wait_for_listeners(monitor, group, namespace, interrupted)
            argv = [sys.executable, '-m', module, '--ros-args', '-r', f'__ns:={namespace}',
                    '--params-file', str(args.params)]
            for override in overrides[name]:
                argv += ['-p', override]
            group.start(name, argv, env=env, log_path=str(logs / f'{name}.log'))
        # Who is who, for an operator (or a test) who must reach one process by its pid.
        (run_dir / 'pids.yaml').write_text(yaml.safe_dump({p.name: p.pid for p in group.processes}))
        timeout_s = args.timeout_s if args.timeout_s is not None else plan.duration_s + 120.0
        deadline = time.monotonic() + timeout_s
        last_print = 0.0
        while True:
            rclpy.spin_once(monitor, timeout_sec=0.05)
            if interrupted:
                raise RunFailed(f'interrupted by signal {signal.Signals(interrupted[0]).name}')
            dead = group.first_dead()
            if dead is not None:
                raise RunFailed(f'node {dead.name} died (exit status {dead.popen.returncode}); '
                                f'see {dead.log_path}: {_last_line(dead.log_path)}')
            motor = monitor.motor
            if motor is not None and motor.state == MotorState.STATE_FAULT:
                raise RunFailed(f'interlock stopped the table: {motor.fault_reason}')
            if monitor.result is not None and motor is not None and motor.state == MotorState.STATE_DONE:
                break
            if time.monotonic() > deadline:
                raise RunFailed(f'no calibration result within {timeout_s:.0f} s')
            now = time.monotonic()
            if not args.quiet and now - last_print > 0.25:
                last_print = now
                print('\r' + monitor.progress_line(len(plan.legs))[:160].ljust(160), end='', file=sys.stderr, flush=True)
        if not args.quiet:
            print(file=sys.stderr)
        result = monitor.result
        _stop_all(group)
        verdict = {0: 'PASS', 1: 'FAIL', 2: 'INCONCLUSIVE', 3: 'NOT OBSERVABLE'}.get(result.overall_verdict, '?')
        print(f'calibration complete: {verdict}; rank {result.information_rank}/12; run folder {run_dir}')
        if result.summary:
            print(result.summary)
        return 0
    except (RunFailed, CalibRigError) as exc:
        if not args.quiet:
            print(file=sys.stderr)
        if monitor is not None:
            monitor.request_stop()
        _stop_all(group)
        print(f'run_cell: FAILED: {exc}', file=sys.stderr)
        print(f'run_cell: logs in {logs}', file=sys.stderr)
        return 130 if interrupted else 1
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if monitor is not None:
            monitor.destroy_node()
        rclpy.try_shutdown()


# Who must listen to what before the table moves (node → relative topics it subscribes to).
LISTENERS = {'estimator': (TOPIC_IMU, TOPIC_REFERENCE, TOPIC_MOTOR), 'recorder': (TOPIC_IMU, TOPIC_REFERENCE)}


def _wait_for_listeners(monitor: Node, group: ProcessGroup, namespace: str, interrupted: list,
                        timeout_s: float = 60.0) -> None:
    """Until the graph shows LISTENERS' subscriptions (a node that dies meanwhile fails the run)."""
    deadline = time.monotonic() + timeout_s
    prefix = namespace.rstrip('/') + '/'
    while True:
        waiting = []
        for node, topics in LISTENERS.items():
            try:
                subscribed = {name for name, _ in monitor.get_subscriber_names_and_types_by_node(node, namespace)}
            except Exception:  # rclpy raises NodeNameNonExistentError until the node is in the graph
                subscribed = set()
            waiting += [f'{node} on {t}' for t in topics if prefix + t not in subscribed]
        if not waiting:
            return
        dead = group.first_dead()
        if dead is not None:
            raise RunFailed(f'node {dead.name} died (exit status {dead.popen.returncode}) before the plan started; '
                            f'see {dead.log_path}: {_last_line(dead.log_path)}')
        if interrupted:
            raise RunFailed(f'interrupted by signal {signal.Signals(interrupted[0]).name}')
        if time.monotonic() > deadline:
            raise RunFailed(f'not listening after {timeout_s:.0f} s: {", ".join(waiting)}')
        rclpy.spin_once(monitor, timeout_sec=0.1)


def _stop_all(group: ProcessGroup) -> None:
    """Table first, then every process by pid: drivers and models, then the recorder, then the rig."""
    motor = next((p for p in group.processes if p.name == 'motor_command'), None)
    if motor is not None and motor.alive():
        stop_process(motor)  # its shutdown path commands STOP before it closes the port
    group.stop_all()


def _last_line(path: str | None) -> str:
    if not path or not os.path.exists(path):
        return ''
    lines = [line.strip() for line in Path(path).read_text(errors='replace').splitlines() if line.strip()]
    return lines[-1][:300] if lines else '(empty log)'


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return run(args)
    except (RunFailed, CalibRigError) as exc:  # before anything started: bad option or file
        print(f'run_cell: error: {exc}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    raise SystemExit(main())
