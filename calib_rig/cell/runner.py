"""The operator's cell runner: what ros2 launch would have done, plus the progress line.

1. Everything the run depends on is read and checked once, before anything
   starts (core.cell_config.build_cell_config): the plan against the speed
   limit of this sensor spec and table, the node parameters against their
   table (core.node_params), the truth and rig files in simulation, the ports
   file on hardware. A refusal is one line naming file and key; no process
   is started and no run folder is left behind.
2. The simulated rig starts (or the hardware ports are used); the devices'
   sample rates come from the simulator's announcement or the ports file.
3. The run's ``cell_config.yaml`` goes into the run folder, and every node is
   started with it (``-p cell_config_file:=...``): the recorder first so the
   bag holds everything, the motor node last once the estimator and the
   recorder listen.
4. One updating progress line; then:

- plan complete and the calibration result latched → stop everything, exit 0;
- a node dies, the interlock faults, or Ctrl-C → command the table to stop
  first, then end every process by its pid (the recorder last, so the bag is
  closed with the end of the run in it), exit non-zero naming what failed.

Several sensors (``--sensors N``, simulation): the table's nodes (recorder, gateway, encoder,
reference model, motor command) run in the cell's namespace with the table's configuration; each
sensor's IMU driver and estimator run in ``<namespace>/<sensor id>`` with that sensor's
configuration (``sensors/<id>/cell_config.yaml``), ``table/state`` and ``motor/state`` remapped to
the table's. Each sensor's result is in ``sensors/<id>/``; ``summary.yaml`` lists them all.
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from datetime import datetime
from pathlib import Path

import rclpy
import yaml
from rclpy.node import Node

from calib_rig.bag.evidence import add_evidence
from calib_rig.cell.monitor import CellMonitor
from calib_rig.cell.outcomes import VERDICT_OUTCOMES, Outcome
from calib_rig.core.cell_config import (
    DEFAULT_SITE_FILE,
    MAX_SENSORS,
    SENSORS_DIR,
    SIMULATED_SITE_FILE,
    CellConfig,
    Ports,
    RecordedFile,
    Sampling,
    SensorPlace,
    build_cell_config,
    hardware_sensor_places,
    parse_devices,
)
from calib_rig.core.certificate import certificate_markdown
from calib_rig.core.errors import CalibRigError
from calib_rig.core.plan_runner import AT_REST_RAD_S
from calib_rig.core.results import read_calibration
from calib_rig.core.rig_model import DEFAULT_RIG_DESCRIPTION
from calib_rig.core.table_terms import (
    TABLE_NAME,
    TableTermsError,
    table_document,
    table_lines,
    table_summary,
    write_table,
)
from calib_rig.core.yaml_files import load_yaml_file
from calib_rig.process import (
    PRIVATE_ENVIRONMENTS,
    RUNNER_PID_ENV,
    ProcessGroup,
    apply_environment,
    claim_ros_domain,
    private_environment,
    remove_shared_memory_ports,
    stop_process,
)
from calib_rig.sim.config import (
    IMU_MAX_SAMPLE_RATE_HZ,
    IMU_MIN_SAMPLE_RATE_HZ,
    RigConfig,
    load_rig_config,
    with_sensor_count,
)
from calib_rig.sim.errors import SimConfigError
from calib_rig.topics import TOPIC_IMU, TOPIC_MOTOR, TOPIC_REFERENCE, TOPIC_TABLE
from calib_rig_msgs.msg import MotorState

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / 'config'
DEFAULTS = {
    'plan': CONFIG / 'plans' / 'rig_fast.yaml',     # five mountings: the rig terms determined (docs/rig_estimate.md)
    'truth': CONFIG / 'truth' / 'default.yaml',
    'params': CONFIG / 'cell.yaml',
    'rig': CONFIG / 'rig' / 'sim_rig.yaml',
    'rig_tolerances': DEFAULT_RIG_DESCRIPTION,
    'sensor': CONFIG / 'sensors' / 'adis16400.yaml',
    'site': DEFAULT_SITE_FILE,
    'site_simulated': SIMULATED_SITE_FILE,
}
# Start order: recorder first (it must hear everything), the motor node last (it moves the table).
NODE_MODULES = (
    ('recorder', 'calib_rig.nodes.recorder'),
    ('gateway', 'calib_rig.nodes.gateway'),     # the read-only topics onto the factory domain
    ('estimator', 'calib_rig.nodes.estimator'),
    ('reference_model', 'calib_rig.nodes.reference_model'),
    ('imu_driver', 'calib_rig.nodes.imu_driver'),
    ('encoder', 'calib_rig.nodes.encoder'),
    ('motor_command', 'calib_rig.nodes.motor_command'),
)
CELL_CONFIG_NAME = 'cell_config.yaml'


class RunFailed(Exception):
    """The run ended without a calibration; the message says why, ``outcome`` is the exit status."""

    def __init__(self, message: str, *, outcome: Outcome = Outcome.BAD_INPUT) -> None:
        super().__init__(message)
        self.outcome = outcome


def parse_args(argv):
    parser = argparse.ArgumentParser(
        prog='run_cell.sh', description='Run the calibration cell: simulated by default, real ports when '
                                        'the configuration names them.')
    parser.add_argument('--plan', type=Path, default=DEFAULTS['plan'], help='test plan (config/plans/*.yaml)')
    parser.add_argument('--truth', type=Path, action='append', default=None,
                        help='simulation only: the injected sensor errors and noise; once per sensor, in order '
                             f'(default for a sensor without one: {DEFAULTS["truth"].relative_to(REPO)})')
    parser.add_argument('--sensors', type=int, default=1,
                        help=f'simulation only: sensors on the table, 1..{MAX_SENSORS}, each on its own block (the '
                             'rig file\'s sensors list, or spaced evenly round the table at its radius)')
    parser.add_argument('--seed', type=int, default=1, help='simulation only: random seed')
    parser.add_argument('--namespace', default='cell', help='ROS namespace of the whole cell (default: cell)')
    parser.add_argument('--out', type=Path, default=None, help='run folder (default: runs/<time stamp>)')
    parser.add_argument('--params', type=Path, default=DEFAULTS['params'], help='ROS parameter file of the nodes')
    parser.add_argument('--rig', '--rig-config', dest='rig_config', type=Path, default=DEFAULTS['rig'],
                        help='simulation only: the simulated rig and its imperfections (config/rig/sim_rig.yaml)')
    parser.add_argument('--sensor-spec', type=Path, default=DEFAULTS['sensor'], help='sensor specification')
    parser.add_argument('--site', type=Path, default=None,
                        help='the site: local gravity, measured or from latitude and height (default: on hardware '
                             'config/site.yaml, unsurveyed; in simulation config/site_sim.yaml, the simulated lab)')
    parser.add_argument('--imu-rate-hz', type=float, default=None,
                        help='simulation only: the simulated IMU\'s rate, Hz (default: the rig file\'s); on '
                             'hardware the ports file states the rate the IMU is configured to')
    parser.add_argument('--ports', type=Path, default=None,
                        help='hardware: YAML naming the real ports (motor, encoder, imu) and the rates the devices '
                             'are configured to (imu_sample_rate_hz, encoder_sample_period_s); no simulator then')
    parser.add_argument('--timeout-s', type=float, default=None,
                        help='give up when the plan has not completed this long after the start, not counting '
                             'the time a remount waits for the operator (default: plan duration + 120 s); the '
                             f'result then has {RESULT_AFTER_DONE_S:g} s more')
    parser.add_argument('--bag-version', type=int, choices=(8, 9), default=None,
                        help='rosbag2 metadata version of the bag: 9 (Jazzy; default: the params file\'s) '
                             'or 8 (for consumers on older ROS 2)')
    parser.add_argument('--rig-terms', action=argparse.BooleanOptionalAction, default=None,
                        help='estimate the rig terms (radius, lever arms, timing, block) with the 12 and judge on '
                             'the GUM budget\'s u_c (the default, estimate_rig_terms in --params); --no-rig-terms: '
                             'the 12-state sigma, right only on a perfect rig')
    parser.add_argument('--rig-tolerances', type=Path, default=DEFAULTS['rig_tolerances'],
                        help='the tolerance of each rig term, what the cell knows of its rig (cell_rig.yaml)')
    parser.add_argument('--operator', default='', help='who runs the calibration (on the certificate)')
    parser.add_argument('--factory-domain', type=int, default=None,
                        help='the factory ROS domain the gateway publishes the read-only topics on (default: '
                             '$ROS_DOMAIN_ID, else 0, ROS\'s default, where an integrator\'s default setup listens)')
    parser.add_argument('--private-domain', type=int, default=None,
                        help='the cell\'s own DDS domain, shared memory on this host only (default: a free one, '
                             'claimed for the run)')
    parser.add_argument('--private-transport', choices=tuple(PRIVATE_ENVIRONMENTS), default='shm',
                        help='DDS transport inside the cell: shm (default: shared memory, this host only) or '
                             'localhost (UDP over loopback, as DDS traffic between hosts travels: for tests)')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    return parser.parse_args(argv)


def _check_ports_exist(ports: Ports, source: Path) -> None:
    imus = [('imu' if len(ports.imus) == 1 else f'imu[{k}]', url) for k, url in enumerate(ports.imus)]
    for device, url in (('motor', ports.motor), ('encoder', ports.encoder), *imus):
        # A device path must exist; a pyserial URL (socket://, rfc2217://...) is the driver's to open.
        if '://' not in url and not os.path.exists(url):
            raise RunFailed(f'{source}: {device} port {url} does not exist')


def _run_dir(out: Path | None) -> Path:
    """The run folder's path, checked but not created (nothing is left behind by a refused start)."""
    run_dir = out if out is not None else REPO / 'runs' / datetime.now().strftime('%Y%m%d-%H%M%S')
    if run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise RunFailed(f'run folder {run_dir} exists and is not empty: choose another --out')
    return run_dir.resolve()


def truth_files(args) -> list[Path]:
    """One truth file per sensor: those given, in order, then the default for the rest."""
    given = list(args.truth or [])
    if len(given) > args.sensors:
        raise RunFailed(f'{len(given)} --truth files for {args.sensors} sensor{"s" if args.sensors > 1 else ""}: '
                        'give at most one per sensor (--sensors N)')
    return [Path(path).resolve() for path in given] + [DEFAULTS['truth']] * (args.sensors - len(given))


def prepare(args) -> tuple[CellConfig, Path, RigConfig | None, tuple[Sampling, Ports] | None]:
    """Step 1 of the module doc: the whole configuration checked, nothing started, nothing written.

    With several sensors the configuration is the table's (CellConfig.with_sensors); each
    sensor's own comes from it (CellConfig.for_sensor) once the ports are known.
    """
    simulated = args.ports is None
    run_dir = _run_dir(args.out)
    if not simulated and args.imu_rate_hz is not None:
        raise RunFailed('--imu-rate-hz sets the simulated IMU; on hardware the ports file states the rate the '
                        'IMU is configured to (imu_sample_rate_hz), and the driver verifies it')
    if not 1 <= args.sensors <= MAX_SENSORS:
        raise RunFailed(f'--sensors {args.sensors} is outside 1..{MAX_SENSORS}')
    if not simulated and args.sensors > 1:
        raise RunFailed('--sensors is the simulator\'s; on hardware the ports file lists one IMU port per sensor '
                        '(imu: [...]) and where each block stands (sensors: [...])')
    if not simulated and args.truth:
        raise RunFailed('--truth is the simulated sensor\'s; on hardware the sensor is the truth')
    truths = truth_files(args) if simulated else []
    config = build_cell_config(plan_file=args.plan, sensor_spec_file=args.sensor_spec, params_file=args.params,
                               truth_file=truths[0] if simulated else None, simulated=simulated,
                               run_id=run_dir.name, rig_tolerances_file=args.rig_tolerances,
                               site_file=args.site or DEFAULTS['site_simulated' if simulated else 'site'])
    if args.rig_terms is not None:
        config = config.with_override('estimator', 'estimate_rig_terms', bool(args.rig_terms))
    if args.bag_version is not None:
        config = config.with_override('recorder', 'bag_version', args.bag_version)
    rig = devices = None
    if simulated:
        try:
            rig = with_sensor_count(load_rig_config(args.rig_config), args.sensors)
        except SimConfigError as exc:
            raise RunFailed(f'{args.rig_config}: {exc}' if str(args.rig_config) not in str(exc) else str(exc)) from None
        if args.sensors > 1:
            # Each block where the rig file stands it, as the operator measured it (its error is the rig's).
            config = config.with_sensors(tuple(
                SensorPlace(sensor_id=block.sensor_id, radius_m=block.geometry.radius_m,
                            azimuth_rad=block.geometry.azimuth_rad) for block in rig.sensor_blocks))
        elif abs(rig.geometry.radius_m - config.plan.radius_m) > 1e-12:
            raise RunFailed(f'{args.rig_config}: geometry.radius_m = {rig.geometry.radius_m:g} m but the plan '
                            f'{config.plan.source} has radius_m = {config.plan.radius_m:g} m: the simulated sensor '
                            'sits where the plan says (a radius error is geometry.radius_error_m)')
        if args.imu_rate_hz is not None and not IMU_MIN_SAMPLE_RATE_HZ <= args.imu_rate_hz <= IMU_MAX_SAMPLE_RATE_HZ:
            raise RunFailed(f'--imu-rate-hz {args.imu_rate_hz:g} is outside '
                            f'{IMU_MIN_SAMPLE_RATE_HZ:g}..{IMU_MAX_SAMPLE_RATE_HZ:g} Hz')
    else:
        ports_file = Path(args.ports)
        document = load_yaml_file(ports_file, what='ports file')
        devices = parse_devices(document, source=str(ports_file), simulated=False)
        _check_ports_exist(devices[1], ports_file)
        places = hardware_sensor_places(document, devices[1], source=str(ports_file))
        if places:
            config = config.with_sensors(places)
    return config, run_dir, rig, devices


def _wait_for_ports(ports_file: Path, sim, timeout_s: float = 20.0) -> tuple[Sampling, Ports]:
    """The simulator's announcement: its ports and the rates it really runs at."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if not sim.alive():
            raise RunFailed(f'the simulator exited with status {sim.popen.returncode} before serving its ports; '
                            f'see {sim.log_path}: {_last_line(sim.log_path)}')
        if ports_file.is_file():
            return parse_devices(yaml.safe_load(ports_file.read_text()), source=str(ports_file), simulated=True)
        time.sleep(0.05)
    raise RunFailed(f'the simulator did not write {ports_file} within {timeout_s} s')


# A sensor's own nodes: one of each per sensor when the table carries several (the reference model is the
# table's: one for every sensor, the encoder read once).
SENSOR_NODES = ('estimator', 'imu_driver')
SUMMARY_NAME = 'summary.yaml'


def launch_list(sensor_ids: tuple[str, ...]) -> list[tuple[str, str, str, str]]:
    """(process name, node, module, sensor id or '') in start order: NODE_MODULES, the sensor nodes once a sensor."""
    entries = []
    for node, module in NODE_MODULES:
        if node in SENSOR_NODES and sensor_ids:
            entries += [(f'{node}@{sensor_id}', node, module, sensor_id) for sensor_id in sensor_ids]
        else:
            entries.append((node, node, module, ''))
    return entries


def _node_argv(name: str, module: str, *, namespace: str, config_file: Path, run_dir: Path,
               factory_domain: int, private_transport: str, sensor_id: str = '',
               sensor_ids: tuple[str, ...] = ()) -> list[str]:
    if name == 'gateway':   # not a cell node: it bridges the private domain to the factory's
        return [sys.executable, '-m', module, '--namespace', namespace, '--factory-domain', str(factory_domain),
                '--private-transport', private_transport, *(('--sensors', ','.join(sensor_ids)) if sensor_ids else ())]
    if sensor_id:
        # The sensor's namespace under the cell's, and the table's streams at the cell's names (ros2 launch's
        # PushRosNamespace with remappings): its nodes run unchanged, their relative names under <cell>/<id>.
        remaps = [arg for topic in (TOPIC_TABLE, TOPIC_MOTOR) for arg in ('-r', f'{topic}:={namespace}/{topic}')]
        run_dir = run_dir / SENSORS_DIR / sensor_id
        config_file = run_dir / CELL_CONFIG_NAME
        namespace = f'{namespace}/{sensor_id}'
    else:
        remaps = []
    argv = [sys.executable, '-m', module, '--ros-args', '-r', f'__ns:={namespace}', *remaps,
            '-p', f'cell_config_file:={config_file}']
    # Where to write: the only per-node fact that is not in the cell configuration.
    if name == 'recorder':
        argv += ['-p', f'output_dir:={run_dir / "bag"}']
    elif name == 'estimator':
        argv += ['-p', f'output_dir:={run_dir}']
    return argv


class OperatorConsole:
    """The operator at the runner's terminal: each line read from standard input is one Enter.

    A remount is confirmed only here, never by a message: the runner passes the word to the motor
    node through that node's standard input, a pipe only this process holds. End of input is kept
    (``closed``): with nobody to confirm, a run that needs a remount is aborted with the table at rest.
    """

    def __init__(self, stream) -> None:
        import queue
        import threading
        self._lines: queue.SimpleQueue[str] = queue.SimpleQueue()
        self.closed = False
        self._stream = stream
        threading.Thread(target=self._read, name='operator-console', daemon=True).start()

    def _read(self) -> None:
        for line in self._stream:
            self._lines.put(line)
        self.closed = True

    def presses(self) -> int:
        """How many Enters arrived since the last call."""
        n = 0
        while not self._lines.empty():
            self._lines.get_nowait()
            n += 1
        return n


def _mounting_text(config: CellConfig, leg_index: int) -> str:
    leg = config.plan.legs[leg_index]
    m = leg.mounting
    # A turned leg places the sensor in the block the other way (core.plan): the person must be told.
    turned = (', the sensor turned 180° in the block about the block\'s normal (its z axis)'
              if leg.sensor_turned_180 else '')
    return (f'leg {leg_index + 1}/{len(config.plan.legs)} ({leg.name}): '
            f'φ {m.phi_deg:g}°, ψ {m.psi_deg:g}°, θ {m.theta_deg:g}°{turned}')


def _serve_operator(console: OperatorConsole | None, monitor: CellMonitor, motor, config: CellConfig,
                    prompted: set[int]) -> None:
    """Hardware remounts: prompt once the table is at rest, forward each Enter that answers a prompt."""
    if console is None:
        return
    motor_state = monitor.motor
    awaiting = motor_state is not None and motor_state.awaiting_remount
    leg = motor_state.leg_index if motor_state is not None else -1
    if awaiting and leg not in prompted:
        prompted.add(leg)
        which = (f'every sensor ({", ".join(config.sensor_ids)}), each on its block,' if config.sensors
                 else 'the sensor')
        print(f'\nrun_cell: the table is at rest. Mount {which} for {_mounting_text(config, leg)}, '
              'then press Enter (Ctrl-C or end of input aborts)', file=sys.stderr, flush=True)
    presses = console.presses()
    if presses and not awaiting:
        speeds = monitor.table_speeds_rad_s()
        state = f'ω = {max(speeds):.3f} rad/s' if speeds else 'its speed is not known'
        print(f'\nrun_cell: remount not confirmed: no remount is awaited now (the table may still turn: {state}); '
              'press Enter when asked', file=sys.stderr, flush=True)
    elif presses and awaiting:
        motor.popen.stdin.write(f'CONFIRM {leg}\n'.encode('ascii'))
        motor.popen.stdin.flush()
        print(f'run_cell: remount for leg {leg + 1} confirmed by the operator', file=sys.stderr, flush=True)
    elif awaiting and console.closed:
        raise RunFailed('end of input: nobody at the terminal to confirm the remount for '
                        f'{_mounting_text(config, leg)}; the run is aborted with the table at rest',
                        outcome=Outcome.ABORTED)


def run(args) -> Outcome:
    config, run_dir, _, hardware = prepare(args)   # refusals here: exit 2, nothing started
    sensor_ids = config.sensor_ids
    simulated = hardware is None
    truths = truth_files(args) if simulated else []   # one a sensor, resolved once for the simulator and the configs
    (run_dir / 'logs').mkdir(parents=True, exist_ok=True)
    logs = run_dir / 'logs'
    namespace = '/' + args.namespace.strip('/')
    group = ProcessGroup()
    priorities = _Priorities(group)
    # Two domains: the cell's private one (shared memory, this host only) and the factory's, where the
    # gateway publishes the read-only set. This process's own participant (the monitor) is a private one.
    factory_domain = args.factory_domain if args.factory_domain is not None else int(os.environ.get('ROS_DOMAIN_ID', 0))
    private_domain, domain_claim = (args.private_domain, None) if args.private_domain is not None \
        else claim_ros_domain()
    if domain_claim is not None:   # ours alone: ports earlier processes left would keep their old queues
        remove_shared_memory_ports(private_domain)
    if private_domain == factory_domain:
        raise RunFailed(f'the private domain {private_domain} is the factory domain: the cell would be on the '
                        'factory network; choose another --private-domain', outcome=Outcome.BAD_INPUT)
    # RUNNER_PID_ENV: each process started stops when this one dies, even by SIGKILL (end_with_runner).
    env = apply_environment(dict(os.environ, ROS_DOMAIN_ID=str(private_domain), PYTHONUNBUFFERED='1',
                                 **{RUNNER_PID_ENV: str(os.getpid())}),
                            private_environment(args.private_transport))
    os.environ.clear()
    os.environ.update(env)
    monitor = None
    interrupted = []
    console = None if simulated else OperatorConsole(sys.stdin)

    def on_signal(signum, _frame):
        interrupted.append(signum)

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        if simulated:
            ports_file = run_dir / 'sim_ports.yaml'
            sim_argv = [sys.executable, '-m', 'calib_rig.sim', *(a for t in truths for a in ('--truth', str(t))),
                        '--sensors', str(args.sensors),
                        '--seed', str(args.seed), '--config', str(Path(args.rig_config).resolve()),
                        '--ports-file', str(ports_file)]
            if args.imu_rate_hz is not None:
                sim_argv += ['--imu-rate-hz', str(args.imu_rate_hz)]
            sim = group.start('simulator', sim_argv, env=env, log_path=str(logs / 'simulator.log'))
            priorities.apply(sim)
            sampling, ports = _wait_for_ports(ports_file, sim)
        else:
            assert hardware is not None
            sampling, ports = hardware
        config = config.with_devices(sampling=sampling, ports=ports)
        (run_dir / 'domains.yaml').write_text(yaml.safe_dump({'private': private_domain, 'factory': factory_domain,
                                                              'private_transport': args.private_transport}))
        config_file = run_dir / CELL_CONFIG_NAME
        config_file.write_text(config.to_yaml())
        sensor_configs = _write_sensor_configs(config, run_dir, truths=truths)
        rclpy.init(args=None, signal_handler_options=rclpy.signals.SignalHandlerOptions.NO)
        monitor = CellMonitor(namespace, spec=config.spec, progress=not args.quiet, sensor_ids=sensor_ids)
        motor = None
        for process_name, name, module, sensor_id in launch_list(sensor_ids):
            if name == 'motor_command':
                # The table moves only once the estimator and the recorder listen to the streams:
                # an estimator still starting when the plan starts would miss its first pairs.
                _wait_for_listeners(monitor, group, namespace, interrupted, sensor_ids=sensor_ids)
            argv = _node_argv(name, module, namespace=namespace, config_file=config_file, run_dir=run_dir,
                              factory_domain=factory_domain, private_transport=args.private_transport,
                              sensor_id=sensor_id, sensor_ids=sensor_ids)
            # The motor node's standard input is the operator's channel (OperatorConsole).
            started = group.start(process_name, argv, env=env, log_path=str(logs / f'{process_name}.log'),
                                  stdin=subprocess.PIPE if name == 'motor_command' else None)
            priorities.apply(started)
            if name == 'motor_command':
                motor = started
        # Who is who, for an operator (or a test) who must reach one process by its pid.
        (run_dir / 'pids.yaml').write_text(yaml.safe_dump({p.name: p.pid for p in group.processes}))
        plan = config.plan
        # Two deadlines. The plan's: its duration + 120 s, moved on by the time a remount waits for the
        # operator (a person at the cell takes what it takes). The result's: RESULT_AFTER_DONE_S after the
        # plan completed (the estimate and the report's plots take long on a loaded machine).
        timeout_s = args.timeout_s if args.timeout_s is not None else plan.duration_s + 120.0
        deadline = time.monotonic() + timeout_s
        done_seen_s: float | None = None
        last_loop_s = time.monotonic()
        last_print = 0.0
        prompted: set[int] = set()
        tty = sys.stderr.isatty()
        while True:
            rclpy.spin_once(monitor, timeout_sec=0.05)
            if interrupted:
                raise RunFailed(f'interrupted by signal {signal.Signals(interrupted[0]).name}',
                                outcome=Outcome.INTERRUPTED)
            dead = group.first_dead()
            if dead is not None:
                raise RunFailed(f'node {dead.name} died (exit status {dead.popen.returncode}); '
                                f'see {dead.log_path}: {_last_line(dead.log_path)}', outcome=Outcome.NODE_FAILURE)
            if monitor.guard.foreign:
                raise RunFailed(f'a foreign participant in the cell: {monitor.guard.summary}', outcome=Outcome.ABORTED)
            motor_state = monitor.motor
            if motor_state is not None and motor_state.state == MotorState.STATE_FAULT:
                raise RunFailed(f'interlock stopped the table: {motor_state.fault_reason}', outcome=Outcome.ABORTED)
            if monitor.all_results and motor_state is not None and motor_state.state == MotorState.STATE_DONE:
                break
            _serve_operator(console, monitor, motor, config, prompted)
            now = time.monotonic()
            if motor_state is not None and motor_state.awaiting_remount:
                deadline += now - last_loop_s
            last_loop_s = now
            if done_seen_s is None and motor_state is not None and motor_state.state == MotorState.STATE_DONE:
                done_seen_s = now
            if done_seen_s is not None and now > done_seen_s + RESULT_AFTER_DONE_S:
                raise RunFailed(f'no calibration result within {RESULT_AFTER_DONE_S:g} s after the plan completed',
                                outcome=Outcome.ABORTED)
            if done_seen_s is None and now > deadline:
                raise RunFailed(f'the plan did not complete within {timeout_s:.0f} s (remount waits for the '
                                'operator not counted)', outcome=Outcome.ABORTED)
            if not args.quiet and now - last_print > (0.25 if tty else PLAIN_PROGRESS_PERIOD_S):
                last_print = now
                _progress(monitor.progress_line(len(plan.legs)), tty=tty)
        if not args.quiet and tty:
            print(file=sys.stderr)
        results = dict(monitor.results)
        _bring_to_rest(monitor, quiet=args.quiet)
        _stop_all(group)
        if not sensor_ids:
            result = results['']
            _seal_run_folder(run_dir, config, operator=args.operator)
            verdict = VERDICT_NAMES.get(result.overall_verdict, '?')
            print(f'calibration complete: {verdict}; rank {result.information_rank}/12; run folder {run_dir}')
            if result.summary:
                print(result.summary)
            return VERDICT_OUTCOMES.get(result.overall_verdict, Outcome.INTERNAL_ERROR)
        for sensor_id, sensor_config in zip(sensor_ids, sensor_configs, strict=True):
            _seal_run_folder(run_dir / SENSORS_DIR / sensor_id, sensor_config, operator=args.operator,
                             bag=run_dir / 'bag', sensor_id=sensor_id)
        outcome, entries, table_text = _write_summary(run_dir, config, results)
        print(f'calibration complete: {outcome.name.replace("_", " ")} over {len(sensor_ids)} sensors; '
              f'run folder {run_dir}')
        for entry in entries:
            aborted = f'ABORTED ({entry["aborted"]}), ' if 'aborted' in entry else ''
            print(f'  {entry["id"]}: {aborted}{entry["verdict"]}; rank {entry["information_rank"]}/12; '
                  f'{entry["calibration"]}')
        for line in table_text:
            print(f'  {line}')
        return outcome
    except (RunFailed, CalibRigError) as exc:
        if not args.quiet and sys.stderr.isatty():
            print(file=sys.stderr)
        if monitor is not None:
            monitor.request_stop(timeout_s=STOP_ANSWER_TIMEOUT_S)
            _await_stop_reported(monitor)
            _bring_to_rest(monitor, quiet=args.quiet)
        _stop_all(group)
        print(f'run_cell: FAILED: {exc}', file=sys.stderr)
        print(f'run_cell: logs in {logs}', file=sys.stderr)
        if interrupted:
            return Outcome.INTERRUPTED
        return exc.outcome if isinstance(exc, RunFailed) else Outcome.NODE_FAILURE
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if monitor is not None:
            monitor.destroy_node()
        rclpy.try_shutdown()
        if domain_claim is not None:
            domain_claim.close()


# Scheduling priority (niceness) by process, set as each starts. Under a competing load the interlock's
# 20 ms loop is served first (the reaction times in the README are met so), then the samples' path from
# the serial ports to the estimator (its latency IMU stamp → ErrorState; the simulator stands for devices
# that have processors of their own), then the rest at the default: the recorder and the gateway, whose
# queues absorb a delay, and this runner.
NICENESS = {'motor_command': -10, 'simulator': -5, 'imu_driver': -5, 'encoder': -5, 'reference_model': -5,
            'estimator': -5}
# Without the right to raise a priority (not root) every process is lowered by this instead: the order matters.
UNPRIVILEGED_SHIFT = 10
# The interlock's chain runs in the real-time class (SCHED_FIFO, this priority; above every normal process,
# whatever its niceness): the motor node and the encoder node whose ω it judges, ~17 % of one core together
# with four sensors at 819.2 Hz (bench/RESULTS.md). By niceness alone, with four sensors and both cores busy
# besides, the interlock judged ω up to 149 ms old (bench/encoder_view_age.py), and 150-400 ms in the
# reaction tests; with this, 73 ms. The simulator stays out: in the real-time class too it took the IMU
# drivers' time (all four sensors' streams went stale for 0.5 s, and the recorder fell 4-6 s behind).
# Refused (no CAP_SYS_NICE, or no real-time budget in the cgroup): the niceness above, and a warning.
REALTIME_PRIORITY = {'motor_command': 20, 'encoder': 20}


def niceness(process_name: str) -> int:
    """NICENESS of a process: by its node (``estimator@sensor_2`` is an estimator)."""
    return NICENESS.get(process_name.split('@')[0], 0)


def _threads(pid: int) -> list[int]:
    return [int(task.name) for task in sorted(Path(f'/proc/{pid}/task').iterdir())] or [pid]


def _set_niceness(pid: int, niceness: int) -> None:
    """Niceness is per thread on Linux: set it on every thread there is now; later ones inherit it."""
    for thread in _threads(pid):
        os.setpriority(os.PRIO_PROCESS, thread, niceness)


def _set_realtime(pid: int, priority: int) -> None:
    """SCHED_FIFO at ``priority`` on every thread there is now; threads made later inherit it (glibc)."""
    for thread in _threads(pid):
        os.sched_setscheduler(thread, os.SCHED_FIFO, os.sched_param(priority))


class _Priorities:
    """NICENESS applied to each process the runner starts, shifted for all once raising one is refused;
    REALTIME_PRIORITY to those it names, until the class is refused once."""

    def __init__(self, group: ProcessGroup) -> None:
        self._group = group
        self.shift = 0
        self.realtime_refused = ''   # why the real-time class was refused, once it was

    def apply(self, process) -> None:
        self._apply_niceness(process)
        priority = REALTIME_PRIORITY.get(process.name.split('@')[0])
        if priority is None or self.realtime_refused:
            return
        try:
            _set_realtime(process.pid, priority)
        except PermissionError as exc:
            self.realtime_refused = f'{exc.strerror}'
            print(f'warning: the real-time scheduling class was refused ({self.realtime_refused}): the interlock '
                  'runs by niceness only, and under a competing load its reaction times are not assured',
                  file=sys.stderr, flush=True)
        except (FileNotFoundError, ProcessLookupError):
            pass   # it died at once; the loop reports it

    def _apply_niceness(self, process) -> None:
        try:
            _set_niceness(process.pid, niceness(process.name) + self.shift)
        except PermissionError:
            if self.shift:
                return
            self.shift = UNPRIVILEGED_SHIFT
            for started in self._group.processes:
                if started.alive():
                    try:
                        _set_niceness(started.pid, niceness(started.name) + self.shift)
                    except (PermissionError, FileNotFoundError, ProcessLookupError):
                        pass
        except (FileNotFoundError, ProcessLookupError):
            pass   # it died at once; the loop reports it


# The table stops (STOP ramps down at the controller's ramp, ≥ 1 rad/s²) well within this; then ESTOP brakes.
REST_TIMEOUT_S = 30.0
ESTOP_TIMEOUT_S = 10.0
# The runner reads the encoder only from _bring_to_rest on (CellMonitor.listen_to_encoder): its reader matches
# the encoder's writer within this, or the encoder is taken for gone.
ENCODER_JOIN_S = 2.0


# A loaded machine answers a service late; the stop is reported on motor/state (and recorded) within this.
STOP_ANSWER_TIMEOUT_S = 5.0
# After the plan completed, the estimator has this long for the final estimate, calibration.yaml and the
# report's plots (a run under a triple load once needed 170 s; an otherwise idle machine takes a few seconds).
RESULT_AFTER_DONE_S = 600.0


def _await_stop_reported(monitor: CellMonitor) -> None:
    """Until motor/state shows the table stopped (FAULT, DONE or IDLE), bounded.

    The processes are ended only after the motor node has published why it stopped, so the bag
    holds that state: ending them at once could close the bag before it arrived.
    """
    deadline = time.monotonic() + STOP_ANSWER_TIMEOUT_S
    stopped = (MotorState.STATE_FAULT, MotorState.STATE_DONE, MotorState.STATE_IDLE)
    while time.monotonic() < deadline:
        motor = monitor.motor
        if motor is None or motor.state in stopped:
            return
        rclpy.spin_once(monitor, timeout_sec=0.05)


def _bring_to_rest(monitor: CellMonitor, *, quiet: bool) -> bool:
    """Until every fresh speed channel reads rest; STOP, and ESTOP after REST_TIMEOUT_S. True at rest.

    The processes are ended only after this: a table still turning when the drivers go would be
    left to the controller's watchdog.
    """
    deadline = time.monotonic() + REST_TIMEOUT_S
    braked = False
    said = False
    monitor.listen_to_encoder()
    while True:
        rclpy.spin_once(monitor, timeout_sec=0.05)
        speeds = monitor.table_speeds_rad_s()
        # Both channels judge once the encoder's reader has matched; one that stays silent ENCODER_JOIN_S
        # (a dead encoder node) leaves the controller's speed alone, as a stale channel does.
        if speeds and max(speeds) < AT_REST_RAD_S and not monitor.encoder_joining(join_s=ENCODER_JOIN_S):
            return True
        now = time.monotonic()
        if not said and not quiet:
            print('run_cell: waiting for the table to come to rest before ending the cell', file=sys.stderr,
                  flush=True)
            said = True
        if now > deadline and not braked:
            print(f'run_cell: the table is not at rest {REST_TIMEOUT_S:g} s after STOP '
                  f'(|ω| = {max(speeds) if speeds else float("nan"):.3f} rad/s): ESTOP', file=sys.stderr, flush=True)
            monitor.request_stop(emergency=True)
            braked, deadline = True, now + ESTOP_TIMEOUT_S
        elif now > deadline:
            print('run_cell: no speed channel shows the table at rest; ending the cell anyway '
                  '(the controller\'s watchdog brakes a table without commands)', file=sys.stderr, flush=True)
            return False


# Not a terminal (a log file, a pipe): a plain line this often instead of the updating one.
PLAIN_PROGRESS_PERIOD_S = 10.0


def _progress(line: str, *, tty: bool) -> None:
    """One updating line that fits the terminal (no wrapping), or a plain line when the output is not one."""
    if tty:
        width = max(20, shutil.get_terminal_size((100, 24)).columns - 1)
        print('\r' + line[:width].ljust(width), end='', file=sys.stderr, flush=True)
    else:
        print(line, file=sys.stderr, flush=True)


def _software_version() -> str:
    try:
        done = subprocess.run(['git', '-C', str(REPO), 'describe', '--always', '--dirty'], capture_output=True,
                              text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return 'version unknown (no git)'
    return done.stdout.strip() if done.returncode == 0 else 'version unknown (not a git checkout)'


VERDICT_NAMES = {0: 'PASS', 1: 'FAIL', 2: 'INCONCLUSIVE', 3: 'NOT OBSERVABLE'}


def _write_sensor_configs(config: CellConfig, run_dir: Path, *, truths: list[Path]) -> list[CellConfig]:
    """Each sensor's own configuration, in ``sensors/<id>/cell_config.yaml`` (none for a single sensor)."""
    configs = []
    for index, sensor_id in enumerate(config.sensor_ids):
        truth = RecordedFile(str(truths[index]), truths[index].read_text()) if truths else None
        sensor_config = config.for_sensor(index, truth=truth)
        folder = run_dir / SENSORS_DIR / sensor_id
        folder.mkdir(parents=True, exist_ok=True)
        (folder / CELL_CONFIG_NAME).write_text(sensor_config.to_yaml())
        configs.append(sensor_config)
    return configs


def overall_outcome(outcomes: list[Outcome]) -> Outcome:
    """Of several sensors: PASS only if every one passed; else FAIL if one failed; else the least decided
    (an aborted sensor's, ABORTED, above an undecided one's)."""
    if all(o is Outcome.PASS for o in outcomes):
        return Outcome.PASS
    if Outcome.FAIL in outcomes:
        return Outcome.FAIL
    return max(o for o in outcomes if o is not Outcome.PASS)


def _write_summary(run_dir: Path, config: CellConfig, results: dict) -> tuple[Outcome, list[dict]]:
    """``summary.yaml``: each sensor's identity, place and verdict, and the run's outcome (its exit status).

    A sensor whose run did not complete (its IMU went silent while the table went on for the others)
    is ABORTED, named with the reason its calibration.yaml gives.
    """
    sensors, outcomes = [], []
    for place in config.sensors:
        result = results[place.sensor_id]
        run = read_calibration(run_dir / SENSORS_DIR / place.sensor_id / 'calibration.yaml')
        outcomes.append(Outcome.ABORTED if not run.run_complete else
                        VERDICT_OUTCOMES.get(result.overall_verdict, Outcome.INTERNAL_ERROR))
        sensors.append({
            'id': place.sensor_id,
            # The ADIS16400 burst carries no serial number: the identity is the spec's part name and the block.
            'identity': f'{config.spec.name} on block {place.sensor_id} (no serial number in the data stream)',
            'radius_m': place.radius_m, 'azimuth_rad': place.azimuth_rad,
            'verdict': VERDICT_NAMES.get(result.overall_verdict, '?'),
            'information_rank': int(result.information_rank),
            'calibration': f'{SENSORS_DIR}/{place.sensor_id}/calibration.yaml',
            'report': f'{SENSORS_DIR}/{place.sensor_id}/report.md',
            **({'aborted': run.incomplete_reason} if not run.run_complete else {})})
    outcome = overall_outcome(outcomes)
    table_entry, table_text = _write_table(run_dir, config)
    document = {'run_id': config.run_id, 'plan': config.plan.name, 'outcome': outcome.name,
                'exit_status': int(outcome), 'sensors': sensors, 'table': table_entry}
    (run_dir / SUMMARY_NAME).write_text(yaml.safe_dump(document, sort_keys=False))
    return outcome, sensors, table_text


def _write_table(run_dir: Path, config: CellConfig) -> tuple[dict, list[str]]:
    """``table.yaml``: the table's tilt once from every sensor that finished (core.table_terms); summary.yaml's
    entry for it and the lines to print. A failure here costs the table's terms, never a sensor's result."""
    sensors = [(p.sensor_id, p.azimuth_rad, run_dir / SENSORS_DIR / p.sensor_id) for p in config.sensors]
    try:
        table = table_document(sensors, run_id=config.run_id)
    except TableTermsError as exc:
        why = ' '.join(str(exc).split())
        return {'file': None, 'tilt_estimated': False, 'why': why}, [f'table: tilt not estimated: {why}']
    write_table(table, run_dir / TABLE_NAME)
    return table_summary(table), table_lines(table)


def _seal_run_folder(run_dir: Path, config: CellConfig, *, operator: str, bag: Path | None = None,
                     sensor_id: str = '') -> None:
    """Once the recorder has closed the bag: its evidence into calibration.yaml, the certificate into report.md.

    ``run_dir`` the folder of the result (a sensor's, of several); ``bag`` the run's bag (``run_dir/bag``).
    """
    calibration_path = run_dir / 'calibration.yaml'
    if not calibration_path.is_file():
        return
    try:
        evidence = add_evidence(calibration_path, bag if bag is not None else run_dir / 'bag', sensor=sensor_id)
    except CalibRigError as exc:
        print(f'run_cell: the bag\'s evidence could not be added: {exc}', file=sys.stderr)
    else:
        if evidence.get('pairs_missing_from_bag'):
            print(f'run_cell: the bag lacks {evidence["pairs_missing_from_bag"]} of the pairs the result used (the '
                  'recorder lost them): a replay of this bag cannot equal this result', file=sys.stderr)
    report = run_dir / 'report.md'
    if report.is_file():
        # The ADIS16400 burst carries no serial number: the identity is the spec's part name.
        section = certificate_markdown(calibration=yaml.safe_load(calibration_path.read_text()), config=config,
                                       operator=operator, software_version=_software_version(),
                                       sensor_identity=f'{config.spec.name} (no serial number in the device\'s '
                                                       'data stream)')
        with report.open('a') as stream:
            stream.write(section)


# Who must listen to what before the table moves (node → relative topics it subscribes to).
LISTENERS = {'estimator': (TOPIC_IMU, TOPIC_REFERENCE, TOPIC_MOTOR), 'recorder': (TOPIC_IMU, TOPIC_REFERENCE)}


def listener_topics(namespace: str, sensor_ids: tuple[str, ...]) -> list[tuple[str, str, list[str]]]:
    """(node, its namespace, the absolute topics it must subscribe to) before the table moves."""
    cell = namespace.rstrip('/')
    if not sensor_ids:
        return [(node, namespace, [f'{cell}/{t}' for t in topics]) for node, topics in LISTENERS.items()]
    out = []
    for sensor_id in sensor_ids:
        out.append(('estimator', f'{cell}/{sensor_id}',
                    [f'{cell}/{t}' if t == TOPIC_MOTOR else f'{cell}/{sensor_id}/{t}' for t in LISTENERS['estimator']]))
    out.append(('recorder', namespace, [f'{cell}/{sensor_id}/{t}' for sensor_id in sensor_ids
                                        for t in LISTENERS['recorder']]))
    return out


def _wait_for_listeners(monitor: Node, group: ProcessGroup, namespace: str, interrupted: list,
                        timeout_s: float = 60.0, sensor_ids: tuple[str, ...] = ()) -> None:
    """Until the graph shows LISTENERS' subscriptions (a node that dies meanwhile fails the run)."""
    deadline = time.monotonic() + timeout_s
    while True:
        waiting = []
        for node, node_namespace, topics in listener_topics(namespace, sensor_ids):
            try:
                subscribed = {name for name, _ in monitor.get_subscriber_names_and_types_by_node(node, node_namespace)}
            except Exception:  # rclpy raises NodeNameNonExistentError until the node is in the graph
                subscribed = set()
            waiting += [f'{node} on {t}' for t in topics if t not in subscribed]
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
    """The exit status is the run's outcome (calib_rig.cell.outcomes; the README lists them)."""
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        return int(run(args))
    except (RunFailed, CalibRigError) as exc:  # before anything started: bad option or file
        print(f'run_cell: error: {exc}', file=sys.stderr)
        return int(Outcome.BAD_INPUT)


if __name__ == '__main__':
    raise SystemExit(main())
