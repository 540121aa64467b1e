"""Whether a recording's IMU is fast enough for a model bundle, and, when it is not, what to set
on the autopilot so that its next log is."""

from __future__ import annotations

from fdid.recording.model import Recording

# ArduCopter LOG_BITMASK bits (ArduCopter/Parameters.cpp): 18 Fast IMU, 19 Raw IMU
LOG_BITMASK_FAST_IMU = 1 << 18
LOG_BITMASK_RAW_IMU = 1 << 19
# PX4 SDLOG_PROFILE bits (src/modules/logger/params.c): 3 System identification, 4 High rate
SDLOG_PROFILE_SYSID = 1 << 3
SDLOG_PROFILE_HIGH_RATE = 1 << 4


def too_slow(rec: Recording, required_hz: float, source: str = "auto") -> str | None:
    """None when the chosen IMU source is at least ``required_hz``; else one plain paragraph:
    the rate found, the rate needed and what to set on the autopilot to log faster."""
    name = rec.source(source)
    rate = rec.rate_hz(name)
    if rate >= required_hz:
        return None
    head = (
        f"{rec.path.name}: IMU {name} is logged at {rate:.1f} Hz, below the {required_hz:.0f} Hz "
        f"the model needs: the flight cannot be monitored from this log."
    )
    return f"{head} {how_to_log_faster(rec.kind, rec.params, required_hz)}"


def how_to_log_faster(kind: str, params: dict[str, float], required_hz: float) -> str:
    """What to set on the autopilot for a faster IMU in its next ``kind`` log (``bin``,
    ``ulg``, ``tlog``), with the log's own parameter values where it has them."""
    if kind == "bin":
        mask = params.get("LOG_BITMASK")
        now = f" (this log's LOG_BITMASK is {int(mask)})" if mask is not None else ""
        want = f"{int(mask) | LOG_BITMASK_FAST_IMU}" if mask is not None else "it"
        return (
            f"ArduPilot logs IMU at 25 Hz by default: set LOG_BITMASK bit 18 'Fast IMU' "
            f"(add {LOG_BITMASK_FAST_IMU}: {want}){now} to log IMU at the main loop rate "
            f"(SCHED_LOOP_RATE, 400 Hz on a copter), or bit 19 'Raw IMU' with INS_RAW_LOG_OPT "
            f"for ACC/GYR at sensor rate; INS_LOG_BAT_MASK (the batch sampler) logs only bursts, "
            f"for FFT analysis."
        )
    if kind == "ulg":
        prof = params.get("SDLOG_PROFILE")
        now = f" (this log's SDLOG_PROFILE is {int(prof)})" if prof is not None else ""
        return (
            f"PX4: set SDLOG_PROFILE bit 4 'High rate' (add {SDLOG_PROFILE_HIGH_RATE}) or bit 3 "
            f"'System identification' (add {SDLOG_PROFILE_SYSID}){now} to log sensor_combined "
            f"at its full rate; it needs a reboot."
        )
    return (
        f"Ask the autopilot to stream its IMU message at {required_hz:.0f} Hz or more: ArduPilot "
        f"SRn_RAW_SENS on the telemetry port (n), PX4 the MAVLink stream rate (mavlink stream "
        f"-s HIGHRES_IMU -r {required_hz:.0f}); the daemon asks for it itself when live "
        f"(MAV_CMD_SET_MESSAGE_INTERVAL)."
    )
