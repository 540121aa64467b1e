"""What a streamer holds back while a block of IMU samples waits to be computed (a recording with
no live link: ``Flight.run`` gathers a block's inputs and computes its samples at once).

The IMU and motor-output messages of the block are booked and numbered when they fall due, as if
sent, and framed together when the samples exist: one numpy record array per message kind, whole
frames written column by column (``framing.frame_rows``), and for a tlog the whole block's records,
time stamps included, as one byte string. Anything else sent meanwhile (telemetry, acks) is held as
ready frames. Either way the sinks receive the same bytes, in the same order, as from sending each
message the moment it fell due.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from fdid.units import MG_PER_MSS, to_int16_units
from firmware_sim.framing import (
    HIGHRES_FIELDS,
    OUTPUT_CHANNELS,
    UINT32_WRAP,
    Framer,
    frame_rows,
    payload_dtype,
)
from firmware_sim.imu import ImuBlock

AXES = ("x", "y", "z")
INT_FIELDS = [a + k for k in ("acc", "gyro", "mag") for a in AXES]  # xacc .. zmag
READY, IMU, OUTPUTS = 0, 1, 2  # what a held entry is
Frames = list[bytes]
StampRows = Callable[[np.ndarray], np.ndarray]  # vehicle times (m,) -> tlog stamps (m, 8) uint8


def imu_ints(block: ImuBlock) -> np.ndarray:
    """Each sample of a block in RAW_IMU / SCALED_IMU* units (mG, mrad/s, mgauss): (n, 9)."""
    return np.concatenate(
        (
            to_int16_units(block.accel_mss, MG_PER_MSS),
            to_int16_units(block.gyro_rads, 1000.0),
            to_int16_units(block.mag_gauss, 1000.0),
        ),
        axis=1,
    )


class HeldBlock:
    """Entries in send order: ready frames, IMU instants (``add_imu``) and motor-output messages
    (``add_outputs``); ``frames`` or ``tlog_bytes`` turns them into what the sinks get."""

    def __init__(self, framer: Framer, dialect: Any, dtypes: dict[type, np.dtype]) -> None:
        self.framer = framer
        self._dtypes = dtypes  # the streamer's cache, kept across blocks
        m = dialect
        self.imu_classes = (
            m.MAVLink_raw_imu_message,
            m.MAVLink_scaled_imu_message,
            m.MAVLink_highres_imu_message,
            m.MAVLink_scaled_imu2_message,
        )
        self._servo = m.MAVLink_servo_output_raw_message
        self._actuator = m.MAVLink_actuator_output_status_message
        self.order: list[tuple[int, int, Any]] = []  # (sent at, READY/IMU/OUTPUTS, frames/index)
        self._imu: list[tuple[int, int, int, int]] = []  # (stamp, due mask, first seq, slot)
        self._out: list[tuple[int, int, int, int, int, int]] = []  # (time, seq, pwm x4)
        self._out_cls: type | None = None

    def __bool__(self) -> bool:
        return bool(self.order)

    def add_ready(self, t_usec: int, frames: Frames) -> None:
        self.order.append((t_usec, READY, frames))

    def add_imu(self, t_usec: int, stamp_usec: int, mask: int, seq: int, slot: int) -> None:
        """IMU messages due at ``t_usec`` (bit i of ``mask``: ``imu_classes[i]``), numbered from
        ``seq``, carrying sample ``slot`` of the block stamped ``stamp_usec``."""
        self.order.append((t_usec, IMU, len(self._imu)))
        self._imu.append((stamp_usec, mask, seq, slot))

    def add_outputs(self, t_usec: int, seq: int, servo: bool, pwm_us: list[int]) -> None:
        """One motor-output message: SERVO_OUTPUT_RAW (``servo``) or ACTUATOR_OUTPUT_STATUS."""
        self._out_cls = self._servo if servo else self._actuator
        p0, p1, p2, p3 = pwm_us
        self.order.append((t_usec, OUTPUTS, len(self._out)))
        self._out.append((t_usec, seq, p0, p1, p2, p3))

    # --- payloads ---------------------------------------------------------------------------
    def _records(self, cls: type, m: int) -> np.ndarray:
        dtype = self._dtypes.get(cls)
        if dtype is None:
            dtype = self._dtypes[cls] = payload_dtype(cls)
        return np.zeros(m, dtype=dtype)

    def _imu_kinds(self, imu0: ImuBlock, imu1: ImuBlock) -> list[tuple[np.ndarray, Any]]:
        """Per IMU message kind: (rows of ``_imu`` that carry it, their frames as a matrix, or
        None when they must be framed one by one, or a list of frames)."""
        entries = self._imu
        stamp = np.array([e[0] for e in entries], dtype=np.int64)
        mask = np.array([e[1] for e in entries])
        seq0 = np.array([e[2] for e in entries])
        slots = np.array([e[3] for e in entries])
        ints0 = imu_ints(imu0)
        ints1 = None
        kinds = []
        for bit, cls in enumerate(self.imu_classes):
            rows = np.flatnonzero(mask & (1 << bit))
            if not len(rows):
                kinds.append((rows, []))
                continue
            rec = self._records(cls, len(rows))
            s = slots[rows]
            if bit == 2:  # HIGHRES_IMU: SI floats
                rec["time_usec"] = stamp[rows]
                for k, a in enumerate(AXES):
                    rec[a + "acc"] = imu0.accel_mss[s, k]
                    rec[a + "gyro"] = imu0.gyro_rads[s, k]
                    rec[a + "mag"] = imu0.mag_gauss[s, k]
                rec["abs_pressure"] = 1013.25
                rec["temperature"] = imu0.temperature_degc
                rec["fields_updated"] = HIGHRES_FIELDS
            else:
                if bit == 0:
                    rec["time_usec"] = stamp[rows]
                else:
                    rec["time_boot_ms"] = stamp[rows] // 1000
                if bit == 3 and ints1 is None:
                    ints1 = imu_ints(imu1)
                ints = (ints0 if bit < 3 else ints1)[s]
                for k, name in enumerate(INT_FIELDS):
                    rec[name] = ints[:, k]
                temp = imu0.temperature_degc if bit < 3 else imu1.temperature_degc
                rec["temperature"] = round(temp * 100)
            # the frame's number: the entry's first, plus the due kinds before this one
            before = mask[rows] & ((1 << bit) - 1)
            rank = sum((before >> b) & 1 for b in range(bit)) if bit else 0
            seq = (seq0[rows] + rank) & 0xFF
            kinds.append((rows, self._frames_of(cls, rec, seq)))
        return kinds

    def _outputs_kind(self) -> Any:
        """The motor-output messages' frames: a matrix, or a list (``_frames_of``)."""
        out = self._out
        if not out:
            return []
        cls = self._out_cls
        a = np.array(out, dtype=np.int64)
        rec = self._records(cls, len(out))
        if cls is self._servo:  # ArduPilot's µs, its uint32 time wrapping as on the wire
            rec["time_usec"] = a[:, 0] % UINT32_WRAP
            for k in range(4):
                rec[f"servo{k + 1}_raw"] = a[:, 2 + k]
        else:  # PX4's actuator_outputs: the pulse widths in µs as floats; active = noutputs
            rec["time_usec"] = a[:, 0]
            rec["active"] = OUTPUT_CHANNELS
            rec["actuator"][:, :4] = a[:, 2:6]
        return self._frames_of(cls, rec, a[:, 1] & 0xFF)

    def _frames_of(self, cls: type, rec: np.ndarray, seq: np.ndarray) -> Any:
        matrix = frame_rows(self.framer, cls, rec, seq)
        if matrix is not None:
            return matrix
        raw, size = rec.tobytes(), rec.dtype.itemsize
        frame = self.framer.frame_payload
        return [
            frame(cls, raw[j * size : (j + 1) * size], int(s)) for j, s in enumerate(seq.tolist())
        ]

    # --- what the sinks get -----------------------------------------------------------------
    def frames(self, imu0: ImuBlock, imu1: ImuBlock) -> list[tuple[int, Frames]]:
        """(sent at, frames of that instant) for every entry, in order: for any sink."""
        kinds = self._imu_kinds(imu0, imu1) if self._imu else []
        return self._by_entry(kinds, self._outputs_kind())

    def _by_entry(self, kinds: list, outputs: Any) -> list[tuple[int, Frames]]:
        """``frames`` from the kinds' frames already made."""
        imu_frames: list[Frames] = [[] for _ in self._imu]
        for rows, frames in kinds:
            for r, f in zip(rows.tolist(), _rows_as_bytes(frames), strict=True):
                imu_frames[r].append(f)
        out_frames = _rows_as_bytes(outputs)
        result = []
        for t_usec, kind, ref in self.order:
            if kind == READY:
                result.append((t_usec, ref))
            elif kind == IMU:
                result.append((t_usec, imu_frames[ref]))
            else:
                result.append((t_usec, [out_frames[ref]]))
        return result

    def tlog_bytes(
        self, imu0: ImuBlock, imu1: ImuBlock, stamp_rows: StampRows, stamp_one: Callable
    ) -> bytes:
        """The whole block as tlog records (each frame after its 8-byte stamp), built a row per
        entry when every IMU instant carries the same messages and every kind framed as a
        matrix; otherwise from ``frames``."""
        kinds = self._imu_kinds(imu0, imu1) if self._imu else []
        outputs = self._outputs_kind()
        masks = {e[1] for e in self._imu}
        uniform = len(masks) <= 1 and all(
            isinstance(f, np.ndarray) or not len(rows) for rows, f in kinds
        )
        if not uniform or not (isinstance(outputs, np.ndarray) or not self._out):
            return b"".join(
                stamp_one(t) + f for t, frames in self._by_entry(kinds, outputs) for f in frames
            )
        imu_rows = out_rows = []
        if self._imu:
            t_imu = np.array([t for t, kind, _ in self.order if kind == IMU], dtype=np.int64)
            stamps = stamp_rows(t_imu)
            parts = []
            for _rows, f in kinds:
                if isinstance(f, np.ndarray):
                    parts += [stamps, f]
            imu_rows = _rows_as_bytes(np.hstack(parts))
        if self._out:
            t_out = np.array([e[0] for e in self._out], dtype=np.int64)
            out_rows = _rows_as_bytes(np.hstack([stamp_rows(t_out), outputs]))
        pieces = []
        for t_usec, kind, ref in self.order:
            if kind == READY:
                pieces += [stamp_one(t_usec) + f for f in ref]
            else:
                pieces.append(imu_rows[ref] if kind == IMU else out_rows[ref])
        return b"".join(pieces)


def _rows_as_bytes(frames: Any) -> Frames:
    """A frame matrix's rows as bytes (a list of frames is returned as it is)."""
    if not isinstance(frames, np.ndarray):
        return frames
    data, width = frames.tobytes(), frames.shape[1]
    return [data[i : i + width] for i in range(0, len(data), width)]
