"""Serve a SimulatedRig on pseudo-terminals, paced to the wall clock.

One pty a device, each as the drivers see it through pyserial:

- motor:   bidirectional; command frames in, reply frames out (devices.motor_protocol)
- encoder: stream of encoder frames, one per k·T_s (devices.encoder_protocol)
- imu:     stream of ADIS16400 bursts, one per k/f_s (devices.imu_protocol); one pty per sensor
           on a rig with several (``RigPorts.imus``, in the rig's order)
- control: what only exists in simulation, one ASCII line each way (docs/protocols/sim_control.md):
      ``MOUNT <phi_rad> <psi_rad> <theta_rad> [TURNED]`` → ``OK``   (the operator remounts every block
                                                          the same way; TURNED: the sensor turned 180° in it)
      ``TIME?``                                 → ``TIME <sim_time_s>``
      ``STATE?``                                → ``OK t=<sim_s> omega=<rad/s> angle=<rad> faults=<list|none>``
      ``FAULT RUNAWAY <alpha_rad_s2>``          → ``OK``   (drive ignores SET_SPEED/SET_RAMP/STOP/DISABLE,
                                                          accelerates at α to the no-load limit; ESTOP brakes)
      ``FAULT ENCODER_GAIN <gain>``             → ``OK``   (encoder angle advances gain × the true angle)
      ``FAULT ENCODER_FREEZE``                  → ``OK``   (the encoder card sends no more frames)
      ``FAULT IMU_SILENT <sensor_id>``          → ``OK``   (that sensor's IMU sends no more bursts)
      ``FAULT CLEAR``                           → ``OK``   (all undone; a runaway's speed stays)
      anything else, or a bad argument          → ``ERR <reason>``

  Every command acts at once, at the rig's present time. ``STATE?`` is the true
  state: unwrapped angle, and the active injected faults in the order
  RUNAWAY,ENCODER_GAIN,ENCODER_FREEZE (``none`` if there are none). Each FAULT
  command, applied or refused, is logged with the sim time, e.g.
  ``sim t=12.345 s: FAULT RUNAWAY 2.0 applied`` (to stderr unless ``log`` is given).

One thread runs the loop: sim time = (wall time since start) · time_scale; on
every tick (when the IMU sends a burst, one tick per tick_s on average) it
advances the rig to that time, writes the frames that fell due (both streams
encoded first, then written one after the other, first one, then the other, in
turn), and answers whatever arrived. So each stream's least latency, from which
a driver stamps, is the same: the tick's work.

Writes never block: a reader that does not keep up first fills the kernel
buffer, then ``max_pending_bytes`` of our own queue, and then the oldest whole
frames are dropped (counted; the next encoder frame carries TX_OVERRUN), as a
device's UART would. A port that nobody has open (the pty master reports
hang-up) discards what it would send, like a serial line with nothing plugged
in, and what a departing reader left unread is flushed so the next reader starts
with fresh data.
"""

from __future__ import annotations

import collections
import dataclasses
import errno
import math
import os
import select
import sys
import termios
import threading
import time
import tty
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar, overload

from calib_rig.devices.encoder_protocol import EncoderStatus, encode_encoder_frame
from calib_rig.devices.imu_protocol import encode_imu_frame
from calib_rig.sim.errors import PtyServerError, SimError
from calib_rig.sim.rig import RigOutput, SimulatedRig

MAX_CONTROL_LINE_BYTES = 256
CONTROL_COMMANDS = ('MOUNT', 'TIME?', 'STATE?', 'FAULT')
FAULT_KINDS = ('RUNAWAY', 'ENCODER_GAIN', 'ENCODER_FREEZE', 'IMU_SILENT', 'CLEAR')
_Item = TypeVar('_Item')


def _log_to_stderr(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _one_number(kind: str, args: list[str], what: str) -> float | str:
    """The single numeric argument of ``FAULT <kind>``, or the ERR reply naming what is wrong."""
    if len(args) != 1:
        return f'ERR FAULT {kind} needs 1 number {what}, got {len(args)} arguments'
    try:
        value = float(args[0])
    except ValueError:
        return f'ERR FAULT {kind} {what} is {args[0]!r}, not a number'
    if not math.isfinite(value):
        return f'ERR FAULT {kind} {what} must be finite, got {args[0]!r}'
    return value


@dataclass(frozen=True, kw_only=True)
class RigPorts:
    """Slave paths of the ptys; pass them to the drivers as pyserial URLs.

    ``imus``: one per sensor, in the rig's order; ``imu`` is the first.
    """

    motor: str
    encoder: str
    imus: tuple[str, ...]
    control: str

    @property
    def imu(self) -> str:
        return self.imus[0]

    def as_dict(self) -> dict[str, str | list[str]]:
        """The announcement's ports: ``imu`` a path with one sensor, a list of them with several."""
        imu: str | list[str] = self.imus[0] if len(self.imus) == 1 else list(self.imus)
        return {'motor': self.motor, 'encoder': self.encoder, 'imu': imu, 'control': self.control}


def imu_port_name(sensor: int) -> str:
    """The name of sensor ``sensor``'s IMU pty in ``port_stats``: imu, then imu_2, imu_3, imu_4."""
    return 'imu' if sensor == 0 else f'imu_{sensor + 1}'


@dataclass(frozen=True, kw_only=True)
class PortStats:
    bytes_written: int
    bytes_read: int
    frames_dropped_overrun: int  # reader too slow: dropped after the buffers filled
    frames_dropped_no_reader: int  # nobody had the port open
    connected: bool


class _Pty:
    """One pty master with a non-blocking outgoing queue of whole frames."""

    def __init__(self, name: str, *, max_pending_bytes: int):
        master_fd, slave_fd = os.openpty()
        try:
            self.path = os.ttyname(slave_fd)
            tty.setraw(slave_fd)  # binary: no echo, no CR/LF translation; persists after close
        finally:
            os.close(slave_fd)  # only readers hold the slave: no reader = hang-up on the master
        os.set_blocking(master_fd, False)
        self.name = name
        self.fd = master_fd
        self._poller = select.poll()
        self._poller.register(master_fd, select.POLLIN)
        self._max_pending = max_pending_bytes
        self._queue: collections.deque[bytes] = collections.deque()
        self._head_offset = 0  # bytes of _queue[0] already written
        self._pending = 0
        self._was_connected = False
        self.overrun = False  # set when frames were dropped; the owner may flag the next frame
        self.bytes_written = self.bytes_read = 0
        self.dropped_overrun = self.dropped_no_reader = 0
        self.connected = False

    def poll(self) -> bool:
        """Refresh ``connected``; return True if bytes are waiting to be read.

        Bytes a reader wrote just before closing are still readable (POLLIN with POLLHUP),
        and are handled now: ``echo MOUNT 0 0 0 > <control pty>`` must work.
        """
        events = self._poller.poll(0)
        mask = events[0][1] if events else 0
        self.connected = not mask & select.POLLHUP
        if self._was_connected and not self.connected:
            self._reader_left()
        self._was_connected = self.connected
        return bool(mask & select.POLLIN)

    def _reader_left(self) -> None:
        # Drop what the reader left unread, in the kernel and in our queue, so the next
        # reader gets present-time frames. Opening the slave briefly is the only way to
        # reach its input queue from here.
        try:
            fd = os.open(self.path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        except OSError:
            pass
        else:
            try:
                termios.tcflush(fd, termios.TCIFLUSH)
            finally:
                os.close(fd)
        self.dropped_no_reader += len(self._queue)
        self._queue.clear()
        self._head_offset = self._pending = 0

    def read(self) -> bytes:
        chunks = []
        while True:
            try:
                data = os.read(self.fd, 4096)
            except BlockingIOError:
                break
            except OSError as exc:
                if exc.errno == errno.EIO:  # the reader went away between poll and read
                    break
                raise
            if not data:
                break
            chunks.append(data)
        data = b''.join(chunks)
        self.bytes_read += len(data)
        return data

    @overload
    def send(self, items: list[bytes], *, flush: bool = True) -> None: ...

    @overload
    def send(self, items: list[_Item], encode: Callable[[_Item], bytes], *, flush: bool = True) -> None: ...

    def send(self, items: list[Any], encode: Callable[[Any], bytes] | None = None, *, flush: bool = True) -> None:
        """Queue ``items`` (bytes, or objects ``encode`` turns into bytes, encoded only if someone listens).

        ``flush`` False: written by the next ``flush()`` (the server writes both streams of a tick together).
        """
        if not items:
            return
        if not self.connected:
            self.dropped_no_reader += len(items)
            return
        frames = [encode(item) for item in items] if encode is not None else items
        self._queue.extend(frames)
        self._pending += sum(len(f) for f in frames)
        if flush:
            self.flush()
        # Over the limit: drop the oldest whole frames, never the one half written.
        first_droppable = 1 if self._head_offset else 0
        while self._pending > self._max_pending and len(self._queue) > first_droppable:
            self._pending -= len(self._queue[first_droppable])
            del self._queue[first_droppable]
            self.dropped_overrun += 1
            self.overrun = True

    def flush(self) -> None:
        """Everything queued in one write (a tick's frames together: one wakeup of the reader, not one a frame);
        what the kernel's buffer does not take stays queued, the frame half written at the head."""
        queue = self._queue
        if not queue:
            return
        data = queue[0] if len(queue) == 1 else b''.join(queue)
        try:
            n = os.write(self.fd, memoryview(data)[self._head_offset:])
        except BlockingIOError:
            return  # kernel buffer full: the reader is behind
        except OSError as exc:
            if exc.errno == errno.EIO:
                return
            raise
        self.bytes_written += n
        self._pending -= n
        offset = self._head_offset + n
        while queue and offset >= len(queue[0]):
            offset -= len(queue.popleft())
        self._head_offset = offset

    def stats(self) -> PortStats:
        return PortStats(bytes_written=self.bytes_written, bytes_read=self.bytes_read,
                         frames_dropped_overrun=self.dropped_overrun,
                         frames_dropped_no_reader=self.dropped_no_reader, connected=self.connected)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class RigPtyServer:
    """Runs ``rig`` on its ptys from ``start()`` until ``stop()``. Usable as a context manager.

    Every ``tick_s`` it advances the rig to the present and writes what fell due. 5 ms: about
    four IMU bursts and five encoder frames a write at 819.2 Hz (a UART delivers them one by one;
    the drivers stamp by the frames' counters, not by when a write arrived), and a motor command
    answered within 5 ms. A 2 ms tick cost the simulator a quarter of a core at 819.2 Hz, most
    of it the array work of each tick, which does not grow with the samples in it.
    """

    def __init__(self, rig: SimulatedRig, *, time_scale: float = 1.0, tick_s: float = 0.005,
                 max_pending_bytes: int = 65536, record_outputs: bool = False,
                 clock: Callable[[], float] = time.monotonic, log: Callable[[str], None] = _log_to_stderr):
        if not (math.isfinite(time_scale) and time_scale > 0):
            raise PtyServerError(f'time_scale must be > 0, got {time_scale!r}')
        if not 0 < tick_s <= 0.1:
            raise PtyServerError(f'tick_s must be in (0, 0.1] s, got {tick_s!r}')
        self.rig = rig  # owned by the server thread while it runs; read its truth via take_outputs()
        self.time_scale = time_scale
        self._tick_s = tick_s
        self._max_pending = max_pending_bytes
        self._record = record_outputs
        self._clock = clock
        self._log = log  # one line per FAULT command, called from the server thread
        self._outputs: list[RigOutput] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._ptys: dict[str, _Pty] = {}
        self._imu_names = tuple(imu_port_name(k) for k in range(rig.n_sensors))
        self._control_buffer = bytearray()
        self._sim_time_s = rig.time_s
        self._wall0_s: float | None = None
        self._writes = 0
        self._system_time_at_sim_zero_s: float | None = None
        self.error: BaseException | None = None  # what ended the loop, if it did not end by stop()
        self.ports: RigPorts | None = None

    # --- life cycle ----------------------------------------------------------------------------------

    def start(self) -> RigPorts:
        """Open the ptys and start the loop thread; returns at once with the slave paths."""
        if self._thread is not None:
            raise PtyServerError('server already started')
        try:
            for name in ('motor', 'encoder', *self._imu_names, 'control'):
                self._ptys[name] = _Pty(name, max_pending_bytes=self._max_pending)
        except OSError as exc:
            self._close_ptys()
            raise PtyServerError(f'cannot open a pseudo-terminal: {exc}') from None
        paths = {name: p.path for name, p in self._ptys.items()}
        self.ports = RigPorts(motor=paths['motor'], encoder=paths['encoder'], control=paths['control'],
                              imus=tuple(paths[name] for name in self._imu_names))
        self._wall0_s = self._clock()
        # The host's system clock (what the drivers stamp with) at sim time 0, so that a tool can
        # compare each sample's stamp with its true time: t_system = anchor + t_sim / time_scale.
        # time.time() − time.monotonic() read back to back; the server's clock is monotonic.
        self._system_time_at_sim_zero_s = (time.time() - time.monotonic() + self._wall0_s
                                           - self.rig.time_s / self.time_scale)
        self._thread = threading.Thread(target=self._run, name='sim-rig-pty', daemon=True)
        self._thread.start()
        return self.ports

    def stop(self, timeout_s: float = 5.0) -> None:
        """End the loop, join the thread, close every master fd. Idempotent."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise PtyServerError(f'server thread did not stop within {timeout_s} s')
        self._close_ptys()

    def __enter__(self) -> RigPtyServer:
        if self._thread is None:
            self.start()
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.stop()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    @property
    def sim_time_s(self) -> float:
        return self._sim_time_s

    @property
    def system_time_at_sim_zero_s(self) -> float:
        """time.time() at sim time 0 (only meaningful with the default monotonic clock); after start()."""
        if self._system_time_at_sim_zero_s is None:
            raise PtyServerError('system_time_at_sim_zero_s is known once the server has started')
        return self._system_time_at_sim_zero_s

    def port_stats(self) -> dict[str, PortStats]:
        return {name: p.stats() for name, p in self._ptys.items()}

    def take_outputs(self) -> list[RigOutput]:
        """The RigOutputs produced since the last call (only with ``record_outputs=True``)."""
        with self._lock:
            outputs, self._outputs = self._outputs, []
        return outputs

    def _close_ptys(self) -> None:
        for p in self._ptys.values():
            p.close()

    # --- the loop ------------------------------------------------------------------------------------

    def _run(self) -> None:
        assert self._wall0_s is not None
        wall0, sim0 = self._wall0_s, self.rig.time_s
        # A tick when the IMU sends, every per_tick-th burst (tick_s on average): each burst on a tick
        # is written at once, after the tick's work alone, however fast or slow the IMU's crystal
        # (its own schedule, k / (f_s (1 + δ)) + d). The encoder's frames fall at every phase of
        # those ticks. That is each stream's least latency, what a driver stamps from: the same for
        # both. Ticks tick_s after the last one's work stepped the phase by the work's time, so at
        # 200 Hz the IMU's least latency stood 0.1-0.2 ms above the encoder's; on a grid of wall
        # time, a crystal error moved the IMU's phase, and its latency, steadily (-200 ppm: 1 µs
        # earlier a burst), which a driver takes for the device's clock; at a random phase the
        # IMU's least latency was rarely met (one burst a tick) and wandered by 0.3 ms.
        rig = self.rig
        per_tick = max(1, round(self._tick_s * self.time_scale * rig.config.imu.true_sample_rate_hz))
        tick = -1
        try:
            while True:
                sim_now_s = sim0 + (self._clock() - wall0) * self.time_scale
                tick = max(tick + 1, rig.imu_bursts_sent_by(sim_now_s) // per_tick + 1)
                due_s = wall0 + (rig.imu_send_time_s(tick * per_tick) - sim0) / self.time_scale
                if self._stop.wait(max(due_s - self._clock(), 0.0)):
                    break
                readable = {name: p.poll() for name, p in self._ptys.items()}
                sim_time_s = sim0 + (self._clock() - wall0) * self.time_scale
                # Advance first: a command or a remount acts at the present, after the samples before it.
                self._publish(self.rig.advance(sim_time_s))
                self._sim_time_s = sim_time_s
                motor, control = self._ptys['motor'], self._ptys['control']
                if readable['motor']:
                    replies = self.rig.handle_motor_bytes(motor.read())
                    if replies:
                        motor.send([replies])
                if readable['control']:
                    control.send(self._control_lines(control.read()))
                for name in ('encoder', *self._imu_names):
                    if readable[name]:
                        self._ptys[name].read()  # the streams take no input; discard it
                for p in self._ptys.values():
                    p.flush()
        except BaseException as exc:  # noqa: BLE001 - kept for the owner, who decides
            self.error = exc

    def _publish(self, output: RigOutput) -> None:
        if self._record and output.has_samples:
            with self._lock:
                self._outputs.append(output)
        encoder = self._ptys['encoder']
        frames = output.encoder_frames
        if encoder.overrun and frames:
            # The card tells the host that frames were lost before this one.
            frames = [dataclasses.replace(frames[0], status=frames[0].status | EncoderStatus.TX_OVERRUN),
                      *frames[1:]]
            encoder.overrun = False
        # Every stream encoded before any is written: the samples of a tick then reach their
        # readers microseconds apart, not one stream's encoding (~0.1 ms) after the other, which
        # live showed as an IMU stamp 0.13-0.17 ms later than the encoder's (bench/live_stamps.py).
        # The first stream written wakes its reader first; on two cores the other reader can then
        # wait for a core (~0.2 ms seen). Written first in turn, each stream's least latency is
        # the same.
        encoder.send(frames, encode_encoder_frame, flush=False)
        streams = [encoder]
        for name, imu_output in zip(self._imu_names, output.imus, strict=True):
            imu = self._ptys[name]
            imu.send(imu_output.bursts, encode_imu_frame, flush=False)
            streams.append(imu)
        self._writes += 1
        first = (self._writes + 1) % len(streams)
        for pty in streams[first:] + streams[:first]:
            pty.flush()

    def _control_lines(self, data: bytes) -> list[bytes]:
        self._control_buffer += data
        replies = []
        while True:
            end = self._control_buffer.find(b'\n')
            if end < 0:
                if len(self._control_buffer) > MAX_CONTROL_LINE_BYTES:
                    self._control_buffer.clear()
                    replies.append(b'ERR line too long\n')
                return replies
            line = bytes(self._control_buffer[:end]).strip()
            del self._control_buffer[:end + 1]
            if line:
                replies.append(self._control_command(line.decode('ascii', errors='replace')).encode() + b'\n')

    def _control_command(self, line: str) -> str:
        word, *args = line.split()
        if word == 'TIME?' and not args:
            return f'TIME {self.rig.time_s:.9f}'
        if word == 'STATE?' and not args:
            state = self.rig.true_state()
            faults = ','.join(self.rig.injected_faults) or 'none'
            return (f'OK t={self.rig.time_s:.9f} omega={state.omega_rad_s:.9g} angle={state.angle_rad:.12g} '
                    f'faults={faults}')
        if word in ('TIME?', 'STATE?'):
            return f'ERR {word} takes no arguments, got {" ".join(args)!r}'
        if word == 'FAULT':
            reply, applied = self._fault_command(args)
            when = f'sim t={self.rig.time_s:.3f} s: FAULT {" ".join(args)}'.rstrip()
            self._log(f'{when} {applied}' if reply == 'OK' else f'{when} refused: {reply.removeprefix("ERR ")}')
            return reply
        if word == 'MOUNT':
            turned = len(args) == 4 and args[3] == 'TURNED'
            try:
                phi, psi, theta = (float(a) for a in (args[:3] if turned else args))
            except ValueError:
                return 'ERR MOUNT needs 3 numbers: <phi_rad> <psi_rad> <theta_rad> [TURNED]'
            try:
                self.rig.mount(phi_rad=phi, psi_rad=psi, theta_rad=theta, sensor_turned_180=turned)
            except SimError as exc:
                return f'ERR {exc}'
            return 'OK'
        return f'ERR unknown command {word!r} (known: {", ".join(CONTROL_COMMANDS)})'

    def _fault_command(self, args: list[str]) -> tuple[str, str]:
        """(reply, what the log says after the command when it was applied)."""
        if not args:
            return f'ERR FAULT needs a kind: one of {", ".join(FAULT_KINDS)}', ''
        kind, *rest = args
        rig = self.rig
        if kind == 'RUNAWAY':
            alpha = _one_number(kind, rest, '<alpha_rad_s2>')
            if isinstance(alpha, str):
                return alpha, ''
            if alpha <= 0:
                return f'ERR FAULT RUNAWAY <alpha_rad_s2> must be > 0, got {rest[0]!r}', ''
            rig.inject_runaway(alpha)
            return 'OK', 'applied'
        if kind == 'ENCODER_GAIN':
            gain = _one_number(kind, rest, '<gain>')
            if isinstance(gain, str):
                return gain, ''
            rig.inject_encoder_gain(gain)
            return 'OK', 'applied'
        if kind == 'IMU_SILENT':
            if len(rest) != 1:
                return f'ERR FAULT IMU_SILENT needs 1 sensor id, one of {", ".join(rig.sensor_ids)}', ''
            try:
                rig.inject_imu_silence(rest[0])
            except SimError as exc:
                return f'ERR {exc}', ''
            return 'OK', 'applied'
        if kind in ('ENCODER_FREEZE', 'CLEAR'):
            if rest:
                return f'ERR FAULT {kind} takes no arguments, got {" ".join(rest)!r}', ''
            if kind == 'ENCODER_FREEZE':
                rig.inject_encoder_freeze()
                return 'OK', 'applied'
            cleared = rig.clear_faults()
            return 'OK', f'applied (cleared: {",".join(cleared) or "none"})'
        return f'ERR unknown fault {kind!r} (known: {", ".join(FAULT_KINDS)})', ''
