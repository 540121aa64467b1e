"""Reading IMU samples out of a ``.tlog`` (pymavlink's format: an 8-byte big-endian µs wall-clock
stamp before each MAVLink frame).

Frames are located by their headers, and only the chosen IMU message is decoded, the way the
daemon decodes it off the link: the CRC checked by its frame scanner
(:class:`fdid.daemon.framer.FrameScanner`), the sample read straight from the frame
(:class:`fdid.imu.FrameImuDecoder`, whose conversion is :func:`fdid.imu.decode_imu`'s).
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fdid import mav
from fdid.daemon.framer import FrameScanner
from fdid.errors import DataError
from fdid.imu import IMU_MSG_IDS, IMU_SOURCES, FrameImuDecoder, ImuDecodeError
from fdid.motor_outputs import OUTPUT_MESSAGES, OutputDecodeError, OutputMap, from_frame

log = logging.getLogger(__name__)
_STAMP = 8
_V2, _V1 = 0xFD, 0xFE


@dataclass
class ImuSeries:
    """The IMU samples of one source in a recording: (N,) vehicle µs and (N, 9) SI channels."""

    source: str
    time_usec: np.ndarray
    values: np.ndarray
    system_id: int
    rejected: int = 0
    arrival: np.ndarray | None = None  # (N,) each sample's byte offset in a tlog: arrival order


def scan_frames(data: bytes) -> list[tuple[int, int, int]]:
    """(msgid, start, end) of every MAVLink frame after a tlog stamp, in file order.

    Records are contiguous, so a frame followed by the next record's magic byte (or the end of
    the file) is taken as it is; one followed by anything else must pass pymavlink's CRC check,
    otherwise its magic byte was a stray one in garbage and the scan moves on by one byte."""
    parser = mav.common().MAVLink(None)
    out: list[tuple[int, int, int]] = []
    i, n = 0, len(data)
    while i + _STAMP + 8 <= n:
        j = i + _STAMP
        magic = data[j]
        if magic == _V2:
            length = data[j + 1]
            sig = 13 if data[j + 2] & 0x01 else 0
            end = j + 12 + length + sig
            msgid = data[j + 7] | (data[j + 8] << 8) | (data[j + 9] << 16)
        elif magic == _V1:
            length = data[j + 1]
            end = j + 8 + length
            msgid = data[j + 5]
        else:  # lost sync: step a byte and look again
            i += 1
            continue
        if end > n:
            break
        if (
            end + _STAMP < n
            and data[end + _STAMP] not in (_V2, _V1)
            and not _valid(parser, data[j:end])
        ):
            i += 1
            continue
        out.append((msgid, j, end))
        i = end
    return out


def _valid(parser, frame: bytes) -> bool:
    try:
        parser.decode(bytearray(frame))
    except Exception:  # pymavlink raises a bare MAVError on a bad CRC
        return False
    return True


def read_frames(path: str | Path) -> tuple[bytes, list[tuple[int, int, int]]]:
    """A tlog's bytes and its frames (:func:`scan_frames`); an unreadable file is a DataError."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise DataError(f"{p}: cannot read ({e.strerror})") from None
    return data, scan_frames(data)


def best_imu_source(frames: list[tuple[int, int, int]]) -> str | None:
    """The best IMU message present among ``frames`` (``auto``'s first choice), None if none is."""
    return next(iter(imu_sources_present(frames)), None)


def imu_sources_present(frames: list[tuple[int, int, int]]) -> list[str]:
    """The IMU messages present among ``frames``, in ``auto``'s order of preference."""
    present = {f[0] for f in frames}
    return [s for s in IMU_SOURCES if IMU_MSG_IDS[s] in present]


def read_imu(
    path: str | Path, source: str = "auto", channels: Iterable[int] | None = None
) -> ImuSeries:
    """The IMU samples of ``source`` (or, for ``auto``, the best one present that is mostly
    usable) from a tlog; ``channels``: those the models read (see :class:`FrameImuDecoder`)."""
    p = Path(path)
    data, frames = read_frames(p)
    return imu_of_frames(data, frames, source, p, channels)


def imu_of_frames(
    data: bytes,
    frames: list[tuple[int, int, int]],
    source: str = "auto",
    p: Path | str = "tlog",
    channels: Iterable[int] | None = None,
) -> ImuSeries:
    """:func:`read_imu` of a tlog already read by :func:`read_frames` (``p`` names it in errors).

    ``auto`` takes the first source in preference order whose samples are mostly accepted, as
    the daemon falls back from a source that keeps being rejected."""
    if source != "auto":
        if source not in IMU_MSG_IDS:
            raise DataError(
                f"unknown IMU source {source!r}: choose from auto, {', '.join(IMU_SOURCES)}"
            )
        return _series(data, frames, source, p, channels)
    candidates = imu_sources_present(frames)
    if not candidates:
        raise DataError(f"{p}: no IMU messages ({', '.join(IMU_SOURCES)})")
    first: DataError | None = None
    for name in candidates:
        try:
            series = _series(data, frames, name, p, channels)
        except DataError as e:
            first = first or e
            log.info("%s: %s unusable, trying the next IMU source", p, name)
            continue
        if series.rejected <= len(series.time_usec):
            return series
        log.info(
            "%s: %s mostly rejected (%d of %d), trying the next IMU source",
            p,
            name,
            series.rejected,
            series.rejected + len(series.time_usec),
        )
        first = first or DataError(f"{p}: {name} samples mostly rejected")
    assert first is not None
    raise first


def _series(
    data: bytes,
    frames: list[tuple[int, int, int]],
    source: str,
    p: Path | str,
    channels: Iterable[int] | None,
) -> ImuSeries:
    """The samples of one IMU message; DataError when none is usable."""
    want = IMU_MSG_IDS[source]
    mavlink_map = mav.common().mavlink_map
    scanner = FrameScanner({want: mavlink_map[want].crc_extra})
    decoder = FrameImuDecoder(mavlink_map, channels)
    times: list[int] = []
    rows: list[tuple[float, ...]] = []
    starts: list[int] = []
    sysids: Counter[int] = Counter()
    rejected = 0
    for msgid, start, end in frames:
        if msgid != want:
            continue
        good = scanner.feed(data[start:end], datagram=True)
        if len(good) != 1:
            rejected += 1
            log.debug("%s: rejected frame at %d: bad CRC", p, start)
            continue
        f = good[0]
        try:
            sample = decoder.decode(f.data, f.msg_id, f.mavlink1)
        except ImuDecodeError as e:
            rejected += 1
            log.debug("%s: rejected frame at %d: %s", p, start, e)
            continue
        if sample is None:
            continue
        times.append(sample.time_usec)
        rows.append(sample.values())
        starts.append(start)
        sysids[sample.system_id] += 1
    if not times:
        raise DataError(f"{p}: no usable {source} samples")
    return ImuSeries(
        source,
        np.asarray(times, np.int64),
        np.asarray(rows, np.float64),
        sysids.most_common(1)[0][0],
        rejected,
        np.asarray(starts, np.int64),
    )


@dataclass
class OutputSeries:
    """The motor outputs of one vehicle in a recording: (K,) vehicle µs, (K, M) commands 0..1."""

    source: str
    time_usec: np.ndarray
    motors: np.ndarray
    rejected: int = 0
    arrival: np.ndarray | None = None  # (K,) each sample's byte offset in a tlog: arrival order


def outputs_of_frames(
    data: bytes,
    frames: list[tuple[int, int, int]],
    system_id: int,
    reference_usec: int,
    omap: OutputMap | None = None,
) -> OutputSeries | None:
    """The motor outputs of vehicle ``system_id`` (``SERVO_OUTPUT_RAW`` port 0, else
    ``ACTUATOR_OUTPUT_STATUS``), decoded and scaled as the daemon does (:mod:`fdid.motor_outputs`);
    uint32 times unwrapped onto the IMU's clock from ``reference_usec``. None where there are none.
    Frames with a bad CRC, of another system or with no usable motor values are counted rejected."""
    omap = omap or OutputMap()
    present = {f[0] for f in frames}
    mavlink_map = mav.common().mavlink_map
    for want, name in OUTPUT_MESSAGES.items():
        if want not in present:
            continue
        scanner = FrameScanner({want: mavlink_map[want].crc_extra})
        times: list[int] = []
        rows: list[tuple[float, ...]] = []
        starts: list[int] = []
        rejected = 0
        ref = reference_usec  # each uint32 time unwrapped against the one before it
        for msgid, start, end in frames:
            if msgid != want:
                continue
            good = scanner.feed(data[start:end], datagram=True)
            if len(good) != 1 or good[0].system_id != system_id:
                rejected += 1
                continue
            f = good[0]
            try:
                s = from_frame(f.data, want, f.mavlink1, omap, ref)
            except OutputDecodeError:
                rejected += 1
                continue
            ref = s.time_usec
            times.append(s.time_usec)
            rows.append(s.motors)
            starts.append(start)
        if times:
            t = np.asarray(times, np.int64)
            at = np.asarray(starts, np.int64)
            return OutputSeries(name, t, np.asarray(rows, np.float64), rejected, at)
    return None
