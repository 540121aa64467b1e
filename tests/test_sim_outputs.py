"""The simulated autopilot's motor outputs (issue 15): SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS
decoded from recorded tlogs are the mixer's commands through the PWM chain (nominal thrust curve,
spin limits, 1 µs steps); the uint32 time wraps; rate requests are answered and honoured;
``--outputs none`` records none; the motors as built and the battery are seeded, labelled, and
make the thrust differ from what was commanded (battery sag lowers it)."""

from __future__ import annotations

import json
import math
from collections import Counter
from types import SimpleNamespace

import numpy as np
import pytest

from fdid import mav
from firmware_sim.cli import main
from firmware_sim.environment import Environment
from firmware_sim.flight import Flight, FlightConfig
from firmware_sim.mavlink_out import (
    ACTUATOR_OUTPUT_STATUS,
    RC_CHAN_DEFAULT_HZ,
    SERVO_OUTPUT_RAW,
    Streamer,
    TlogWriter,
)
from firmware_sim.motors import Battery, MotorConfig, MotorSet
from firmware_sim.rotors import Rotors, load_bundled

IMU_HZ = 200.0
WRAP = 1 << 32


def _fly(path, cfg, outputs="servo", output_hz=IMU_HZ, link=None, spy_mixer=False):
    """Fly ``cfg`` into a tlog; returns (flight, label, mixer thrusts per physics step)."""
    flight = Flight(cfg)
    streamer = Streamer(cfg.imu_hz, flight.physics_hz, outputs=outputs, output_hz=output_hz)
    writer = TlogWriter(path)
    streamer.sinks.append(writer)
    thrusts: list[tuple[float, ...]] = []
    if spy_mixer:
        mixer = flight.controller.mixer
        real_mix = mixer.mix

        def mix(*args):
            out = real_mix(*args)
            thrusts.append(tuple(out))
            return out

        mixer.mix = mix  # instance attribute: the controller looks it up on each step
    try:
        label = flight.run(streamer, link=link)
    finally:
        writer.close()
    return flight, label, thrusts


def _chain_pwm(thrust_n: float, motors: dict, max_thrust_n: float) -> int:
    """ArduPilot's thrust linearisation written out independently: normalised thrust -> actuator
    (MOT_THST_EXPO) -> spin_min..spin_max of the PWM range, rounded to 1 µs."""
    e = motors["thrust_expo"]
    n = min(max(thrust_n / max_thrust_n, 0.0), 1.0)
    a = ((e - 1.0) + math.sqrt((1.0 - e) ** 2 + 4.0 * e * n)) / (2.0 * e)
    duty = motors["spin_min"] + (motors["spin_max"] - motors["spin_min"]) * a
    return round(motors["pwm_min_us"] + (motors["pwm_max_us"] - motors["pwm_min_us"]) * duty)


def _of(records, kind):
    return [(t, m) for t, m in records if m.get_type() == kind]


@pytest.fixture(scope="module")
def manoeuvre(tmp_path_factory, read_tlog):
    """A 5 s velocity flight in drawn air, outputs at the IMU rate, the mixer spied on."""
    path = tmp_path_factory.mktemp("outputs") / "servo.tlog"
    cfg = FlightConfig(mission="velocity", duration_s=5.0, seed=3, wind_ms=None)
    flight, label, thrusts = _fly(path, cfg, spy_mixer=True)
    return flight, label, thrusts, read_tlog(path)


def test_servo_outputs_are_the_mixer_commands_through_the_pwm_chain(manoeuvre):
    flight, label, thrusts, records = manoeuvre
    motors = label["motors"]
    tmax = flight.controller.curve.max_thrust_n
    assert motors["nominal_max_thrust_n"] == pytest.approx(tmax, abs=1e-4)
    assert (motors["pwm_min_us"], motors["pwm_max_us"]) == (1000, 2000)
    assert motors["thrust_expo"] == 0.65
    servo = _of(records, "SERVO_OUTPUT_RAW")
    assert abs(len(servo) - IMU_HZ * label["stats"]["duration_s"]) <= 2
    step_usec = 1e6 / label["physics_hz"]
    exact = 0
    for t, m in servo:
        assert m.port == 0 and m.time_usec == t % WRAP
        pwm = (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
        rest = [getattr(m, f"servo{i}_raw") for i in range(5, 17)]
        assert rest == [0] * 12  # no function on outputs 5-16
        # the message at the end of physics step k carries the command of step k
        k = round((t - label["boot_time_usec"]) / step_usec) - 1
        want = tuple(_chain_pwm(x, motors, tmax) for x in thrusts[k])
        assert all(abs(a - b) <= 1 for a, b in zip(pwm, want, strict=True)), (t, pwm, want)
        exact += pwm == want
        assert all(1000 <= p <= 2000 for p in pwm)
    assert exact >= 0.99 * len(servo)  # off by 1 µs only where a thrust sits on a rounding edge
    # a manoeuvring flight: the commands move, motor by motor
    spread = np.ptp(np.array([[m.servo1_raw, m.servo3_raw] for _, m in servo]), axis=0)
    assert (spread > 30).all()


def test_motors_do_not_follow_the_commands_exactly(manoeuvre):
    """The nominal curve is the autopilot's model; the motors as built, the battery's voltage and
    the 1 µs steps make the thrust differ from the mixer's demand."""
    flight, label, thrusts, _ = manoeuvre
    assert label["motors"]["thrust_factor"] != [1.0, 1.0, 1.0, 1.0]
    rotors = Rotors(*load_bundled())
    # each motor's steady thrust at the last command, with its own factor and today's voltage
    demand = thrusts[-1]
    volts = label["battery"]["min_v"]
    ratios = []
    for i, t_n in enumerate(demand):
        pwm = _chain_pwm(t_n, label["motors"], flight.controller.curve.max_thrust_n)
        duty = (pwm - 1000) / 1000
        got = rotors.steady_thrust_n(duty * volts) * label["motors"]["thrust_factor"][i]
        ratios.append(got / t_n)
    assert max(abs(r - 1.0) for r in ratios) > 0.005
    assert all(0.7 < r < 1.3 for r in ratios)


def test_outputs_change_nothing_but_the_stream(tmp_path, read_tlog):
    """servo, actuator and none fly the same physics: the IMU is the same byte for byte, and
    ACTUATOR_OUTPUT_STATUS carries SERVO_OUTPUT_RAW's pulse widths (as PX4's actuator_outputs)."""
    cfg = FlightConfig(mission="hover", duration_s=2.0, seed=8, wind_ms=None)
    runs = {}
    for mode in ("servo", "actuator", "none"):
        path = tmp_path / f"{mode}.tlog"
        _, label, _ = _fly(path, cfg, outputs=mode, output_hz=None if mode == "none" else 50.0)
        runs[mode] = (label, read_tlog(path))
    imu = {m: [x.get_payload() for _, x in _of(r, "HIGHRES_IMU")] for m, (_, r) in runs.items()}
    assert imu["servo"] == imu["actuator"] == imu["none"]
    servo = _of(runs["servo"][1], "SERVO_OUTPUT_RAW")
    act = _of(runs["actuator"][1], "ACTUATOR_OUTPUT_STATUS")
    assert len(servo) == len(act) == pytest.approx(100, abs=2)
    for (t1, s), (t2, a) in zip(servo, act, strict=True):
        assert t1 == t2 == a.time_usec  # uint64: no wrap
        assert a.active == 4
        assert list(a.actuator[:4]) == [s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw]
        assert list(a.actuator[4:]) == [0.0] * 28
    assert not _of(runs["actuator"][1], "SERVO_OUTPUT_RAW")
    kinds = {x.get_type() for _, x in runs["none"][1]}
    assert not kinds & {"SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS"}
    assert runs["none"][0]["outputs"]["message"] is None
    assert runs["actuator"][0]["outputs"]["message"] == "ACTUATOR_OUTPUT_STATUS"
    assert runs["servo"][0]["outputs"] | {"sent": 0} == {
        "mode": "servo",
        "message": "SERVO_OUTPUT_RAW",
        "msg_id": SERVO_OUTPUT_RAW,
        "rate_hz": 50.0,
        "rate_hz_end": 50.0,
        "default_rate_hz": RC_CHAN_DEFAULT_HZ,
        "channels": [1, 2, 3, 4],
        "port": 0,
        "units": "us",
        "sent": 0,
    }
    assert runs["servo"][0]["outputs"]["sent"] == len(servo)


def test_servo_output_time_wraps_as_a_uint32(tmp_path, read_tlog):
    """SERVO_OUTPUT_RAW.time_usec is a uint32: 71.6 minutes after boot it starts again from 0,
    while HIGHRES_IMU's uint64 time goes on."""
    boot = WRAP - 1_000_000  # 1 s before the wrap
    cfg = FlightConfig(
        mission="hover", duration_s=2.0, seed=2, environment=Environment(), boot_time_usec=boot
    )
    path = tmp_path / "wrap.tlog"
    _, label, _ = _fly(path, cfg)
    assert label["boot_time_usec"] == boot
    records = read_tlog(path)
    servo = _of(records, "SERVO_OUTPUT_RAW")
    times = [m.time_usec for _, m in servo]
    assert all(m.time_usec == t % WRAP for t, m in servo)
    drops = [i for i in range(1, len(times)) if times[i] < times[i - 1]]
    assert len(drops) == 1  # exactly one wrap, and in order on either side of it
    i = drops[0]
    assert times[i - 1] > WRAP - 10_000 and times[i] < 10_000
    assert max(times) < WRAP
    imu = [m.time_usec for _, m in _of(records, "HIGHRES_IMU")]
    assert imu[-1] > WRAP and imu == sorted(imu)


# --- rate requests ---------------------------------------------------------------------------


def _command(command, p1=0.0, p2=0.0, target=1):
    return SimpleNamespace(
        get_type=lambda: "COMMAND_LONG",
        target_system=target,
        target_component=1,
        command=command,
        confirmation=0,
        param1=p1,
        param2=p2,
        get_srcSystem=lambda: 255,
        get_srcComponent=lambda: 190,
    )


def _data_stream(stream_id, rate_hz, start=1):
    return SimpleNamespace(
        get_type=lambda: "REQUEST_DATA_STREAM",
        target_system=1,
        target_component=1,
        req_stream_id=stream_id,
        req_message_rate=rate_hz,
        start_stop=start,
        get_srcSystem=lambda: 255,
        get_srcComponent=lambda: 190,
    )


def _parsed_streamer(**kw):
    s = Streamer(IMU_HZ, 400.0, **kw)
    parser = mav.common().MAVLink(None)
    parser.robust_parsing = False
    s.sent = []  # type: ignore[attr-defined]
    s.sinks.append(lambda t, buf: s.sent.extend(parser.parse_buffer(buf) or []))
    return s


def _acks(s):
    return [(m.command, m.result) for m in s.sent if m.get_type() == "COMMAND_ACK"]


def test_servo_rate_requests_are_answered():
    s = _parsed_streamer()
    assert s.interval_us[SERVO_OUTPUT_RAW] == 1e6 / RC_CHAN_DEFAULT_HZ
    assert ACTUATOR_OUTPUT_STATUS not in s.interval_us
    s.handle(_command(511, SERVO_OUTPUT_RAW, 10_000), 0)  # 100 Hz
    assert s.interval_us[SERVO_OUTPUT_RAW] == 10_000
    s.handle(_command(511, SERVO_OUTPUT_RAW, 100), 0)  # 10 kHz: capped at the IMU rate
    assert s.interval_us[SERVO_OUTPUT_RAW] == 5_000
    s.handle(_command(510, SERVO_OUTPUT_RAW), 0)
    reply = [m for m in s.sent if m.get_type() == "MESSAGE_INTERVAL"][-1]
    assert (reply.message_id, reply.interval_us) == (SERVO_OUTPUT_RAW, 5_000)
    s.handle(_command(511, ACTUATOR_OUTPUT_STATUS, 10_000), 0)  # not this vehicle's message
    assert _acks(s) == [(511, 0), (511, 0), (510, 0), (511, 2)]
    s.handle(_command(511, SERVO_OUTPUT_RAW, -1), 0)
    assert s.interval_us[SERVO_OUTPUT_RAW] == -1 and s.output_rate_hz() == 0.0
    s.handle(_command(511, SERVO_OUTPUT_RAW, 0), 0)  # 0: back to the default
    assert s.interval_us[SERVO_OUTPUT_RAW] == 1e6 / RC_CHAN_DEFAULT_HZ
    s.handle(_data_stream(3, 25), 0)  # MAV_DATA_STREAM_RC_CHANNELS, as ArduPilot maps it
    assert s.interval_us[SERVO_OUTPUT_RAW] == 40_000
    s.handle(_data_stream(3, 25, start=0), 0)
    assert s.interval_us[SERVO_OUTPUT_RAW] == -1
    s.handle(_data_stream(0, 400), 0)  # all streams: the outputs no faster than the IMU
    assert s.interval_us[SERVO_OUTPUT_RAW] == 5_000
    px4 = _parsed_streamer(outputs="actuator")
    px4.handle(_data_stream(3, 10), 0)
    assert px4.interval_us[ACTUATOR_OUTPUT_STATUS] == 100_000
    assert SERVO_OUTPUT_RAW not in px4.interval_us
    none = _parsed_streamer(outputs="none")
    none.handle(_data_stream(3, 10), 0)
    none.handle(_command(511, SERVO_OUTPUT_RAW, 10_000), 0)
    assert _acks(none) == [(511, 2)]


class _ScriptedLink:
    """A link whose companion computer sends ``script[n]`` at the vehicle's n-th poll (100 Hz)."""

    def __init__(self, script: dict[int, object]) -> None:
        self.script = script
        self.polls = 0
        self._pending: list[object] = []

    def recv_msg(self):
        if self._pending:
            return self._pending.pop()
        self.polls += 1
        if self.polls in self.script:
            self._pending.append(self.script[self.polls])
        return self._pending.pop() if self._pending else None


def test_servo_rate_requests_are_honoured_in_flight(tmp_path, read_tlog):
    """The default 2 Hz, then 50 Hz asked with SET_MESSAGE_INTERVAL at 1 s, 10 Hz with
    REQUEST_DATA_STREAM (RC_CHANNELS) at 2 s, off at 3 s; the rates in vehicle time follow."""
    link = _ScriptedLink(
        {
            100: _command(511, SERVO_OUTPUT_RAW, 20_000),
            200: _data_stream(3, 10),
            300: _data_stream(3, 10, start=0),
        }
    )
    cfg = FlightConfig(mission="hover", duration_s=4.0, seed=4, environment=Environment())
    path = tmp_path / "rates.tlog"
    _, label, _ = _fly(path, cfg, output_hz=None, link=link)
    records = read_tlog(path)
    boot = label["boot_time_usec"]
    per_s = Counter(int((t - boot) // 1_000_000) for t, _ in _of(records, "SERVO_OUTPUT_RAW"))
    assert per_s[0] == pytest.approx(RC_CHAN_DEFAULT_HZ, abs=1)
    assert per_s[1] == pytest.approx(50, abs=2)
    assert per_s[2] == pytest.approx(10, abs=1)
    assert per_s[3] == 0
    acks = [m for _, m in _of(records, "COMMAND_ACK")]
    assert [(a.command, a.result) for a in acks] == [(511, 0)]
    assert label["outputs"]["rate_hz"] == RC_CHAN_DEFAULT_HZ
    assert label["outputs"]["rate_hz_end"] == 0.0


# --- the command line ------------------------------------------------------------------------


def test_fly_outputs_none_records_no_outputs(tmp_path, read_tlog, keep_signal_handlers):
    tlog = tmp_path / "none.tlog"
    argv = ["fly", "--duration", "1.5", "--outputs", "none", "--record", str(tlog)]
    assert main(argv) == 0
    kinds = {m.get_type() for _, m in read_tlog(tlog)}
    assert "HIGHRES_IMU" in kinds
    assert not kinds & {"SERVO_OUTPUT_RAW", "ACTUATOR_OUTPUT_STATUS"}
    label = json.loads(tlog.with_suffix(".json").read_text())
    assert label["outputs"]["message"] is None and label["outputs"]["rate_hz"] == 0.0


def test_fly_outputs_default_to_servo_at_the_imu_rate(tmp_path, read_tlog, keep_signal_handlers):
    tlog = tmp_path / "servo.tlog"
    argv = ["fly", "--duration", "1.5", "--imu-hz", "100", "--record", str(tlog)]
    assert main(argv) == 0
    counts = Counter(m.get_type() for _, m in read_tlog(tlog))
    assert counts["SERVO_OUTPUT_RAW"] == pytest.approx(counts["HIGHRES_IMU"], abs=1)
    label = json.loads(tlog.with_suffix(".json").read_text())
    assert label["outputs"]["rate_hz"] == 100.0


@pytest.mark.parametrize(
    "argv",
    [
        ["--outputs", "none", "--output-hz", "50"],
        ["--output-hz", "500"],  # above the IMU rate
        ["--outputs", "pwm"],
        ["--esc-hz", "10"],
    ],
)
def test_bad_output_arguments_exit_2(argv, tmp_path, capsys, keep_signal_handlers):
    with pytest.raises(SystemExit) as exc:
        rc = main(["fly", "--duration", "1", *argv, "--record", str(tmp_path / "x.tlog")])
        raise SystemExit(rc)
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "error" in err[0]


def test_campaign_records_the_outputs_it_was_asked_for(tmp_path, read_tlog):
    from firmware_sim.campaign import CampaignSpec, run_campaign

    for mode in ("none", "actuator"):
        out = tmp_path / mode
        spec = CampaignSpec(
            flights=1, seed=9, duration_s=8.0, kinds=("prop_loss",), outputs=mode, output_hz=None
        )
        run_campaign(spec, out, workers=1, progress=False)
        label = json.loads((out / "flight_00000.json").read_text())
        kinds = Counter(m.get_type() for _, m in read_tlog(out / "flight_00000.tlog"))
        manifest = json.loads((out / "campaign.json").read_text())
        assert manifest["spec"]["outputs"] == mode
        if mode == "none":
            assert label["outputs"]["message"] is None
            assert "SERVO_OUTPUT_RAW" not in kinds and "ACTUATOR_OUTPUT_STATUS" not in kinds
        else:
            assert label["outputs"]["message"] == "ACTUATOR_OUTPUT_STATUS"
            assert label["outputs"]["rate_hz"] == IMU_HZ
            assert kinds["ACTUATOR_OUTPUT_STATUS"] == pytest.approx(kinds["HIGHRES_IMU"], abs=1)


# --- motors as built, ESC, battery -----------------------------------------------------------


def test_motor_coefficients_are_seeded_and_labelled():
    a, b, c = (Flight(FlightConfig(duration_s=2.0, seed=s)) for s in (5, 5, 6))
    assert a.motor_set == b.motor_set and a.battery.as_dict() == b.battery.as_dict()
    assert a.motor_set != c.motor_set
    assert a.battery.soc_start != c.battery.soc_start
    label = a.label()
    m = label["motors"]
    assert m["thrust_factor"] == list(a.motor_set.thrust_factor)
    assert m["torque_factor"] == list(a.motor_set.torque_factor)
    assert m["inertia_factor"] == list(a.motor_set.inertia_factor)
    assert len(set(m["time_constant_s"])) == 4  # each motor its own time constant
    assert all(0.03 < tau < 0.12 for tau in m["time_constant_s"])
    for key, spread in (("thrust_factor", 0.02), ("torque_factor", 0.02)):
        assert all(abs(f - 1.0) <= 3 * spread + 1e-9 for f in m[key])
        assert any(abs(f - 1.0) > 1e-4 for f in m[key])
    assert (m["spin_min"], m["esc_hz"]) == (0.05, 490.0)
    assert 0.3 <= label["battery"]["soc_start"] <= 0.8
    # the environment, mission and IMUs of a seed are what they were before the motors came
    assert a.environment == b.environment
    still = MotorConfig(thrust_spread=0.0, torque_spread=0.0, time_constant_spread=0.0)
    ideal = MotorSet.draw(np.random.default_rng(0), still)
    assert ideal.thrust_factor == (1.0, 1.0, 1.0, 1.0)


def _steady_thrust(rotors: Rotors, duty: float, volts: float, seconds: float = 1.0) -> float:
    rotors.supply_v = volts
    dt = 1.0 / 400.0
    for _ in range(round(seconds / dt)):
        rotors.step([duty] * 4, dt, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    return sum(rotors.thrust_n)


def test_battery_sag_lowers_the_thrust_of_a_fixed_command():
    rotors = Rotors(*load_bundled())
    fresh = _steady_thrust(rotors, 0.45, 15.6)
    sagged = _steady_thrust(rotors, 0.45, 14.6)
    assert sagged < 0.92 * fresh  # about (14.6 / 15.6)^2
    assert sagged / fresh == pytest.approx((14.6 / 15.6) ** 2, rel=0.03)
    # and the battery sags under load: the terminal voltage falls with the current drawn
    batt = Battery(4, 5.0, 0.5, 0.02)
    assert batt.voltage(40.0) == pytest.approx(batt.voltage(0.0) - 0.8)
    before = batt.open_circuit_v
    batt.drain(3600.0)  # 1 Ah
    assert batt.open_circuit_v < before and batt.soc == pytest.approx(0.3)


def test_sys_status_battery_is_the_sagging_battery(manoeuvre):
    """SYS_STATUS reports the battery the motors run on: voltage falls with current at the
    label's internal resistance."""
    _, label, _, records = manoeuvre
    rows = [
        (m.voltage_battery / 1000, m.current_battery / 100) for _, m in _of(records, "SYS_STATUS")
    ]
    v, i = np.array(rows).T
    assert i.min() > 3.0 and np.ptp(i) > 1.0  # flying draws current, manoeuvres more
    slope = np.polyfit(i, v, 1)[0]
    assert -slope == pytest.approx(label["battery"]["internal_resistance_ohm"], rel=0.25)
    assert v.min() >= label["battery"]["min_v"] - 0.01


def test_the_esc_takes_commands_at_its_own_rate(ideal_imu):
    """At 50 Hz the ESC holds each command for 20 ms (8 physics steps at 400 Hz); at the
    default 490 Hz (above the 400 Hz loop) it takes every step's."""
    for esc_hz, hold in ((50.0, 8), (490.0, 1)):
        cfg = FlightConfig(
            mission="velocity",
            duration_s=1.0,
            seed=1,
            environment=Environment(),
            imu_spec=ideal_imu,
            motor=MotorConfig(esc_hz=esc_hz),
        )
        flight = Flight(cfg)
        pwms, duties = [], []
        real_update, real_step = flight.controller.update, flight.rotors.step

        def update(*args, _real=real_update, _out=pwms):
            _out.append(tuple(_real(*args)))
            return list(_out[-1])

        def step(duty, *args, _real=real_step, _out=duties):
            _out.append(tuple(duty))
            return _real(duty, *args)

        flight.controller.update = update
        flight.rotors.step = step
        label = flight.run(Streamer(cfg.imu_hz, flight.physics_hz, outputs="none"))
        assert label["motors"]["esc_hz"] == esc_hz
        assert len(pwms) == len(duties) == 400
        for k, duty in enumerate(duties):
            taken = pwms[hold * (k // hold)]  # the command at the ESC's last update
            assert duty == pytest.approx([(p - 1000) / 1000 for p in taken], abs=1e-12), k
        changes = sum(duties[k] != duties[k - 1] for k in range(1, len(duties)))
        assert changes <= 400 // hold
        assert changes > 0.3 * 400 / hold  # the commands do move (by 1 µs steps)
