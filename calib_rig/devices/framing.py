"""Shared pieces of the three byte protocols: CRC-16, the resynchronising frame scanner, and
the counter-to-host-time stamping of the two streaming devices.

Every frame of every device is

    sync (2 bytes) | body | CRC-16 (2 bytes, big-endian) over the body (the sync excluded)

CRC-16/CCITT-FALSE: polynomial x^16 + x^12 + x^5 + 1 (0x1021), initial value 0xFFFF, no
reflection, no final XOR. Check value: crc16_ccitt_false(b'123456789') == 0x29B1. It is the
CRC most MCU vendor libraries ship (STM32 CRC unit, TI, Microchip), and it detects every burst
of up to 16 bits, which a byte-wide XOR checksum (NMEA) does not.

Resynchronisation rule (identical for all decoders, never raises):

- bytes before a sync word are skipped (``bytes_discarded``);
- a header the table rejects (motor: unknown kind, length not the kind's) drops one byte;
- a failed CRC with a sync word inside the candidate means the candidate was cut short by a
  new frame (``truncated``): resume at that sync; otherwise it is ``bad_checksum`` and scanning
  resumes at the candidate's last byte (which may begin the next sync);
- a good CRC with an impossible field (``bad_payload``) drops the whole frame;
- ``flush()`` at end of stream counts a partial frame as ``truncated``.

So at any moment ``bytes_received == Σ frame sizes of frames_ok + bytes_discarded + pending``.
"""

from __future__ import annotations

import binascii
import math
import statistics
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Generic, TypeVar

CRC16_POLYNOMIAL = 0x1021
CRC16_INITIAL = 0xFFFF
CRC_SIZE = 2


def crc16_ccitt_false(data: bytes | bytearray | memoryview, crc: int = CRC16_INITIAL) -> int:
    """CRC-16/CCITT-FALSE, MSB first: crc = (crc << 8) ^ T[(crc >> 8) ^ byte] (polynomial 0x1021).

    That is binascii's CRC-CCITT (crc_hqx: polynomial 0x1021, MSB first, no reflection, no final
    XOR) started from ``crc``: C speed for every frame of both streams, which the table loop in
    Python was not (test_framing checks it against a bitwise reference).
    """
    return binascii.crc_hqx(data, crc)


def seal(sync: bytes, body: bytes) -> bytes:
    """sync | body | CRC(body), the CRC big-endian."""
    return sync + body + crc16_ccitt_false(body).to_bytes(CRC_SIZE, 'big')


@dataclass(kw_only=True)
class DecoderStats:
    """Running counts of one decoder; see the module docstring for the exact rule."""

    bytes_received: int = 0
    frames_ok: int = 0
    bad_checksum: int = 0
    bad_header: int = 0
    bad_payload: int = 0
    bytes_discarded: int = 0
    truncated: int = 0


FrameT = TypeVar('FrameT')

# A frame-length rule: given the buffer and the offset of a sync word, return the full frame
# size (sync and CRC included), None when more bytes are needed to tell, or 0 for a bad header.
FrameLength = Callable[[bytearray, int], 'int | None']


def fixed_length(size: int) -> FrameLength:
    return lambda buffer, start: size


class FrameScanner(Generic[FrameT]):
    """Byte-stream to frames: find sync, size the frame, check the CRC, parse the body.

    ``parse(frame)`` gets the whole frame (sync to CRC) and raises ValueError for a field the
    protocol forbids; that frame is counted as ``bad_payload`` and dropped.
    """

    def __init__(self, *, sync: bytes, frame_length: FrameLength, parse: Callable[[bytes], FrameT]):
        if len(sync) != 2:
            raise ValueError('sync word must be 2 bytes')
        self._sync = sync
        self._frame_length = frame_length
        self._parse = parse
        self._buffer = bytearray()
        self.stats = DecoderStats()

    @property
    def pending_bytes(self) -> int:
        return len(self._buffer)

    def feed(self, data: bytes | bytearray | memoryview) -> list[FrameT]:
        stats, sync, buf = self.stats, self._sync, self._buffer
        stats.bytes_received += len(data)
        buf += data
        frames: list[FrameT] = []
        pos = 0
        while True:
            start = buf.find(sync, pos)
            if start < 0:
                # Keep a last byte that may be the first half of a sync split across reads.
                keep = 1 if len(buf) > pos and buf[-1] == sync[0] else 0
                stats.bytes_discarded += len(buf) - pos - keep
                pos = len(buf) - keep
                break
            stats.bytes_discarded += start - pos
            pos = start
            size = self._frame_length(buf, pos)
            if size is None or (size and len(buf) - pos < size):
                break
            if size == 0:
                stats.bad_header += 1
                stats.bytes_discarded += 1
                pos += 1
                continue
            frame = bytes(buf[pos:pos + size])
            if crc16_ccitt_false(memoryview(frame)[2:-CRC_SIZE]) == int.from_bytes(frame[-CRC_SIZE:], 'big'):
                try:
                    parsed = self._parse(frame)
                except ValueError:
                    stats.bad_payload += 1
                    stats.bytes_discarded += size
                else:
                    stats.frames_ok += 1
                    frames.append(parsed)
                pos += size
                continue
            inner = buf.find(sync, pos + 1, pos + size)
            if inner >= 0:
                stats.truncated += 1
                stats.bytes_discarded += inner - pos
                pos = inner
            else:
                stats.bad_checksum += 1
                stats.bytes_discarded += size - 1
                pos += size - 1
        del buf[:pos]
        return frames

    def flush(self) -> None:
        """End of stream: a partial frame left over is truncated; the scanner starts afresh."""
        if self._buffer.startswith(self._sync):
            self.stats.truncated += 1
        self.stats.bytes_discarded += len(self._buffer)
        self._buffer.clear()

    close = flush


# --- stamping of the streaming devices (encoder card, IMU bridge) ---------------------------

COUNTER_MODULUS = 1 << 32  # the uint32 sample counter of both streaming devices


class ScannerDecoder(Generic[FrameT]):
    """A protocol's decoder: a FrameScanner with the protocol's sync, length rule and parser.

    ``feed`` bytes as they arrive, get whole frames; bad bytes are counted in ``stats``, never raised.
    """

    def __init__(self, *, sync: bytes, frame_length: FrameLength, parse: Callable[[bytes], FrameT]):
        self._scanner = FrameScanner(sync=sync, frame_length=frame_length, parse=parse)

    @property
    def stats(self) -> DecoderStats:
        return self._scanner.stats

    @property
    def pending_bytes(self) -> int:
        return self._scanner.pending_bytes

    def feed(self, data: bytes | bytearray | memoryview) -> list[FrameT]:
        return self._scanner.feed(data)

    def flush(self) -> None:
        self._scanner.flush()

    close = flush


@dataclass(frozen=True, kw_only=True)
class StreamStats:
    """Decoder counts plus what the driver learns from the sample counter."""

    bytes_received: int
    frames_ok: int
    bad_checksum: int
    bad_header: int
    bad_payload: int
    bytes_discarded: int
    truncated: int
    samples: int
    lost_frames: int
    duplicate_frames: int
    counter_resets: int
    # How fast the stamp offset grows, ppm of device time: > 0 for a device clock slow against the
    # host's (DriftEstimate); None until measured.
    clock_drift_ppm: float | None = None


# Fraction of a sample period by which the stamp offset may fall per read (SampleClock.observe).
MAX_SLEW = 0.25
# Farther than this above the lower envelope the clock is still acquiring (or the device clock jumped).
ACQUIRE_GAP_S = 1e-3


# The device clock's rate against the host's, from the least-latency candidate of each block.
RATE_BLOCK_S = 1.0          # device time per block
RATE_WINDOW_BLOCKS = 60     # the rate is fitted over the last minute
RATE_MIN_BLOCKS = 10        # fewer: the rate is not known, the bound rises at max_drift
RATE_MARGIN_FLOOR = 2e-6    # the least margin over the fitted rate
RATE_MARGIN_MAX = 100e-6    # a fit less certain than this (3 standard errors: a jittery link) is not used
# A device rate this far from its configured one stops the driver (RateCheck); the drift fit is
# clipped to it.
RATE_TOLERANCE = 0.01


class DriftEstimate:
    """The rate at which a stream's offset (t_receive − k·T_s) grows: the device crystal's error.

    Each block of RATE_BLOCK_S device time contributes its least candidate, the one nearest the
    latency floor. Over the last RATE_WINDOW_BLOCKS the drift is the Theil–Sen slope (median of
    the pairwise slopes: a block whose reads all waited, under load, does not pull it), and
    ``rise`` is that slope plus a margin of three standard errors (from the residuals' MAD), so
    an envelope rising at ``rise`` does not fall behind a device clock the fit underestimates.
    Until RATE_MIN_BLOCKS blocks are in, and while the margin would exceed RATE_MARGIN_MAX (a
    link whose least latency itself scatters by milliseconds), ``drift`` is None and ``rise`` is
    ``max_drift``: the envelope behaves as it did before the drift was measured.
    """

    def __init__(self, *, sample_period_s: float, max_drift: float):
        self._period_s = sample_period_s
        self._max_drift = max_drift
        self._block_counts = max(1, round(RATE_BLOCK_S / sample_period_s))
        self._blocks: deque[tuple[float, float]] = deque(maxlen=RATE_WINDOW_BLOCKS)
        self._current: tuple[int, float, float] | None = None   # (block, device time, least candidate)
        self.drift: float | None = None
        self.rise = max_drift

    def reset(self) -> None:
        self._blocks.clear()
        self._current = None
        self.drift = None
        self.rise = self._max_drift

    def observe(self, counter: int, candidate_s: float) -> bool:
        """One candidate; True when a block closed and the drift was fitted again."""
        block = counter // self._block_counts
        current = self._current
        if current is not None and current[0] == block:
            if candidate_s < current[2]:
                self._current = (block, counter * self._period_s, candidate_s)
            return False
        self._current = (block, counter * self._period_s, candidate_s)
        if current is None:
            return False
        self._blocks.append((current[1], current[2]))
        self._fit()
        return True

    def envelope_s(self, device_time_s: float) -> float | None:
        """The least latency's bound at ``device_time_s`` from the blocks' least candidates, each let
        rise at ``rise`` since: what the envelope would be had it risen at the measured drift all
        along (None while the drift is not measured). A bound that rose too slowly for a slow
        crystal before the drift was known is lifted back to it."""
        if self.drift is None:
            return None
        points = list(self._blocks) + ([self._current[1:]] if self._current is not None else [])
        return min(c + self.rise * (device_time_s - x) for x, c in points)

    def _fit(self) -> None:
        points = list(self._blocks)
        n = len(points)
        if n < RATE_MIN_BLOCKS:
            return
        slopes = [(points[j][1] - points[i][1]) / (points[j][0] - points[i][0])
                  for i in range(n) for j in range(i + 1, n) if points[j][0] > points[i][0]]
        if not slopes:
            return
        drift = statistics.median(slopes)
        x_mean = statistics.fmean(p[0] for p in points)
        y_mean = statistics.fmean(p[1] for p in points)
        residuals = [p[1] - y_mean - drift * (p[0] - x_mean) for p in points]
        r_med = statistics.median(residuals)
        scatter_s = 1.4826 * statistics.median(abs(r - r_med) for r in residuals)
        spread_s2 = sum((p[0] - x_mean) ** 2 for p in points)
        standard_error = scatter_s / math.sqrt(spread_s2) if spread_s2 > 0 else math.inf
        margin = max(3.0 * standard_error, RATE_MARGIN_FLOOR)
        if margin > RATE_MARGIN_MAX:
            self.drift, self.rise = None, self._max_drift
            return
        self.drift = min(max(drift, -RATE_TOLERANCE), RATE_TOLERANCE)
        self.rise = self.drift + margin


class SampleClock:
    """Unwraps a uint32 sample counter and maps device time k·T_s to host time.

    offset = min over frames of (t_receive − k·T_s): the frame with the least serial latency
    bounds the offset from above, so stamps t = offset + k·T_s carry no latency jitter. The
    bound is let rise with elapsed device time, because a device crystal that runs slow by δ
    makes the true offset grow by δ per second and a pure minimum would lag: at ``max_drift``
    until the drift is measured (DriftEstimate, after RATE_MIN_BLOCKS seconds), then at the
    measured drift plus its margin. Rising at max_drift (100 ppm) always, the bound stood up to
    0.4 ms above the latency floor between two low-latency frames, differently for the IMU and
    the encoder: live, the reference was computed up to ±0.3 ms from the IMU sample's time, which
    moved the default plan's result by up to 0.8σ (bench/live_stamps.py).

    After the first ``acquire_s`` of device time, and once within ACQUIRE_GAP_S of that bound
    (the first reads after opening a port can wait tens of ms), the offset runs on at the measured
    drift and moves towards the bound by at most ``max_slew`` × the device time since the last
    read (200 ppm), and each change is spread over the frames since the last read, so stamps are
    a continuous function of k with a slope within 200 ppm of the device's period. A step of even
    0.5 ms in the encoder's stamps, which a late-found lower bound used to cause, bends the
    ±20 ms quadratic fit of the angle into an α spike of ~10 rad/s² at 4 rad/s: seen live as
    a tangential reference 45 % too large on average, while the offline pipeline (exact
    stamps) was right. A 200 ppm slope changes ω by 200 ppm while it lasts, nothing more.
    """

    def __init__(self, *, sample_period_s: float, max_drift: float = 100e-6, max_slew: float = 200e-6,
                 acquire_s: float = 2.0):
        if not (math.isfinite(sample_period_s) and sample_period_s > 0):
            raise ValueError(f'sample period must be > 0 s, got {sample_period_s!r}')
        self.sample_period_s = sample_period_s
        self._max_drift = max_drift
        self._max_slew = max_slew
        self._acquire_counts = acquire_s / sample_period_s
        self._first_counter = 0
        self._last_raw: int | None = None
        self._unwrapped = 0
        self._offset_s: float | None = None
        self._bound_s = 0.0
        self._offset_counter = 0
        self.drift = DriftEstimate(sample_period_s=sample_period_s, max_drift=max_drift)
        self.samples = 0
        self.lost_frames = 0
        self.duplicate_frames = 0
        self.counter_resets = 0

    def unwrap(self, raw_counter: int) -> int | None:
        """The unwrapped counter, or None for a repeated/stale frame the driver should drop."""
        if self._last_raw is None:
            self._unwrapped = raw_counter
        else:
            step = (raw_counter - self._last_raw) % COUNTER_MODULUS
            if step == 0:
                self.duplicate_frames += 1
                return None
            if self._restarts(raw_counter):
                # A counter that jumps back is a device restart: a new time base.
                self.counter_resets += 1
                self._unwrapped = raw_counter
                self._offset_s = None
                self.drift.reset()
            else:
                self.lost_frames += step - 1
                self._unwrapped += step
        self._last_raw = raw_counter
        self.samples += 1
        return self._unwrapped

    def observe(self, counter: int, receive_time_s: float) -> None:
        candidate = receive_time_s - counter * self.sample_period_s
        refitted = self.drift.observe(counter, candidate)
        if self._offset_s is None:
            self._offset_s = self._bound_s = candidate
            self._first_counter = counter
        else:
            elapsed = counter - self._offset_counter
            # The lower envelope, let rise as fast as the device clock may drift.
            self._bound_s = min(self._bound_s + self.drift.rise * elapsed * self.sample_period_s, candidate)
            envelope_s = self.drift.envelope_s(counter * self.sample_period_s) if refitted else None
            if envelope_s is not None:
                self._bound_s = min(envelope_s, candidate)
            if (counter - self._first_counter < self._acquire_counts
                    or self._offset_s - self._bound_s > ACQUIRE_GAP_S):
                # Acquiring: the first reads after opening a port wait longest; a lower bound found
                # late is slewed in at most MAX_SLEW of a period per frame (spread over the read's
                # frames), so each stamp still comes at least (1 − MAX_SLEW) of a period after the last.
                floor = self._offset_s - MAX_SLEW * max(elapsed, 1) * self.sample_period_s
                self._offset_s = max(self._bound_s, floor)
            else:
                # Acquired: the offset runs on at the measured drift and is steered towards the
                # bound by at most max_slew, so stamps keep the device's own period to within it.
                predicted = self._offset_s + (self.drift.drift or 0.0) * elapsed * self.sample_period_s
                step = self._max_slew * elapsed * self.sample_period_s
                self._offset_s = predicted + min(max(self._bound_s - predicted, -step), step)
        self._offset_counter = counter

    def stamp_s(self, counter: int) -> float:
        assert self._offset_s is not None, 'observe() a frame before stamping'
        return self._offset_s + counter * self.sample_period_s

    def stamp_frames(self, frames: list[FrameT], counters: list[int],
                     receive_time_s: float) -> list[tuple[int, float, FrameT]]:
        """(unwrapped counter, stamp_s, frame) for the frames of one read, stale ones dropped.

        All frames of a read share its receive time; the last of them waited least, so the
        offset is updated with the whole read before any of it is stamped.
        """
        out: list[tuple[int, float, FrameT]] = []
        segment: list[tuple[int, FrameT]] = []
        for frame, raw in zip(frames, counters):
            if self._restarts(raw) and segment:
                # Frames before a device restart belong to the old time base: stamp them with it.
                out += self._stamp_segment(segment, receive_time_s)
                segment = []
            counter = self.unwrap(raw)
            if counter is not None:
                segment.append((counter, frame))
        return out + self._stamp_segment(segment, receive_time_s)

    def _restarts(self, raw_counter: int) -> bool:
        return (self._last_raw is not None
                and (raw_counter - self._last_raw) % COUNTER_MODULUS >= COUNTER_MODULUS // 2)

    def _stamp_segment(self, segment: list[tuple[int, FrameT]],
                       receive_time_s: float) -> list[tuple[int, float, FrameT]]:
        if not segment:
            return []
        previous = None if self._offset_s is None else (self._offset_counter, self._offset_s)
        # Every frame of a read shares its receive time; the last one waited least,
        # so it alone bounds the offset (earlier frames give strictly larger candidates).
        last = segment[-1][0]
        self.observe(last, receive_time_s)
        assert self._offset_s is not None
        if previous is None or last <= previous[0]:
            return [(k, self.stamp_s(k), f) for k, f in segment]
        # The offset's change since the last read is spread over this read's frames, so the
        # stamps are continuous in k: a change never shows as a step between two frames.
        k0, offset0 = previous
        slope = (self._offset_s - offset0) / (last - k0)
        return [(k, offset0 + slope * (k - k0) + k * self.sample_period_s, f) for k, f in segment]

    def stats(self, decoder: DecoderStats) -> StreamStats:
        drift = self.drift.drift
        return StreamStats(**vars(decoder), clock_drift_ppm=None if drift is None else drift * 1e6,
                           samples=self.samples, lost_frames=self.lost_frames,
                           duplicate_frames=self.duplicate_frames, counter_resets=self.counter_resets)


class RateCheck:
    """Does the device deliver the sample period the host expects? Decided once, early in the stream.

    With the true period T', the receive times are t_k = offset + k·T' + latency_k. The
    frames with the least serial latency lie on the line's lower envelope, so: a rough T'
    from the first and last frames, then c = t − k·T' in a window at each end of a
    ``span_s`` stretch (host clock: the device's is what is in question), and T' corrected
    by the drift between the two windows' lowest c. That is free of latency jitter to
    ~0.1 % on a loaded machine; a mismatch beyond ``tolerance`` (1 %: ADIS16400 rates
    819.2/(n+1) Hz are ≥ 2.4 % apart above 34 Hz; a crystal is off by ppm) is a wrong rate.

    Unless the whole early window was late: a host still starting its processes reads a backlog
    for a second or more, faster than real time, and its least latency there is far from zero
    (a 3 s check once measured 860.6 Hz for 819.2 Hz that way). So a mismatch is measured again
    over the next ``span_s`` (``attempts`` in all) and is one only if every attempt says so;
    by then the backlog is read. A wrong rate costs ``(attempts − 1) span_s`` more to be named.
    Three: four sensors starting against two busy processes once read a backlog for over 6 s, and
    two attempts both measured too fast (842.4 Hz the second, for 819.2 Hz).
    """

    def __init__(self, *, sample_period_s: float, span_s: float = 3.0, window_s: float = 0.5,
                 tolerance: float = RATE_TOLERANCE, attempts: int = 3):
        if not (sample_period_s > 0 and span_s > 2 * window_s > 0 and tolerance > 0 and attempts >= 1):
            raise ValueError('need sample_period_s > 0, span_s > 2 window_s > 0, tolerance > 0, attempts >= 1')
        self.sample_period_s = sample_period_s
        self.span_s = span_s
        self.window_s = window_s
        self.tolerance = tolerance
        self.attempts = attempts
        self.mismatched_periods_s: list[float] = []   # earlier attempts' measurements, each a mismatch
        self.measured_period_s: float | None = None   # set once decided
        self._first_receive_s: float | None = None
        self._early: list[tuple[int, float]] = []     # (counter, receive time) in the first window
        self._late: list[tuple[int, float]] = []      # ... and in the last

    @property
    def decided(self) -> bool:
        return self.measured_period_s is not None

    @property
    def mismatch(self) -> bool:
        return (self.measured_period_s is not None
                and abs(self.measured_period_s / self.sample_period_s - 1.0) > self.tolerance)

    def restart(self) -> None:
        """A counter restart: a new time base, the check starts again."""
        self._first_receive_s = None
        self._early, self._late = [], []

    def observe(self, counter: int, receive_time_s: float) -> bool:
        """Feed one frame; True once the check has been decided (measured_period_s set)."""
        if self.measured_period_s is not None:
            return True
        if self._first_receive_s is None:
            self._first_receive_s = receive_time_s
        elapsed_s = receive_time_s - self._first_receive_s
        if elapsed_s <= self.window_s:
            self._early.append((counter, receive_time_s))
        elif elapsed_s >= self.span_s - self.window_s:
            self._late.append((counter, receive_time_s))
        if elapsed_s < self.span_s or not self._early or not self._late:
            return False
        (k_first, t_first), (k_last, t_last) = self._early[0], self._late[-1]
        if k_last <= k_first:
            self.restart()
            return False
        rough_s = (t_last - t_first) / (k_last - k_first)
        k0, c0 = min(((k, t - k * rough_s) for k, t in self._early), key=lambda kc: kc[1])
        k1, c1 = min(((k, t - k * rough_s) for k, t in self._late), key=lambda kc: kc[1])
        # c1 − c0 = (k1 − k0)(T' − rough): what the rough estimate got wrong per sample.
        measured_s = rough_s + (c1 - c0) / (k1 - k0) if k1 != k0 else rough_s
        self.restart()
        mismatch = abs(measured_s / self.sample_period_s - 1.0) > self.tolerance
        if mismatch and len(self.mismatched_periods_s) + 1 < self.attempts:
            self.mismatched_periods_s.append(measured_s)   # measure again, from this frame on
            self.observe(counter, receive_time_s)
            return False
        self.measured_period_s = measured_s
        return True
