# /etc/fdid/fdid.yaml: configuration of `fdid run` (systemd/fdid.service passes --config).
# Every key is optional except connect; command-line flags override the file. An unknown key or
# a value of the wrong type stops the daemon with a one-line error naming the key.

# The autopilot link, any pymavlink connection string:
#   udpin:0.0.0.0:14550     listen for a UDP stream (MAVProxy/mavlink-router output, SITL)
#   udpout:192.168.1.10:14550   send to, and hear back from, a UDP endpoint
#   tcp:127.0.0.1:5760      connect to a TCP server; tcpin:0.0.0.0:5760 to be one
#   /dev/ttyAMA0,921600     a serial port (Raspberry Pi UART) at a baud rate
# A serial port that vanishes or a TCP peer that drops is reopened with back-off.
connect: /dev/ttyAMA0,921600

# The model bundle folder (manifest.json, detector.onnx, classifier.onnx); null: the bundle
# shipped with the package (the repository's models/).
models: null

# The alert log, JSON Lines, one event a line, flushed and fsynced per event. "auto" is
# $STATE_DIRECTORY/alerts.jsonl under systemd (StateDirectory=fdid: /var/lib/fdid), else
# ./fdid-alerts.jsonl; null turns it off. SIGHUP (systemctl reload fdid) reopens it.
alert_log: /var/lib/fdid/alerts.jsonl

# What the daemon learnt about the vehicle (ids, armed and landed state, IMU source and rate),
# written at most once a second, so that a restart (crash, kill -9, the watchdog) monitors from
# the first samples instead of after seconds of probing. "auto" is $STATE_DIRECTORY/state.json
# under systemd, else none; null turns it off. Not used when older than state_max_age_s.
state_file: auto
state_max_age_s: 60.0

# More endpoints that get every STATUSTEXT, FDID_FAULT and HEARTBEAT (the input link always
# does), e.g. a ground station on the radio link or the network.
alerts_to: []
#  - udpout:192.168.1.20:14550

# The vehicle to watch: auto (the first autopilot HEARTBEAT) or a MAVLink system id 1..255.
system_id: auto

# The IMU message: auto (the best the vehicle sends: HIGHRES_IMU, RAW_IMU, SCALED_IMU,
# SCALED_IMU2, SCALED_IMU3, in that order) or one of those names.
imu_source: auto

# Raise alerts only while the vehicle is armed and airborne (HEARTBEAT, EXTENDED_SYS_STATE), so
# carrying it around on the ground raises nothing. An autopilot that never reports a landed
# state counts as airborne while armed.
alert_only_airborne: true

# ONNX Runtime threads for the models.
ort_threads: 1

# Skip both models on windows that the bundle's model gate finds plainly normal (most of a
# steady hover; the decisions are those of running them, docs/daemon.md). false runs them on
# every window, as for a bundle without a gate.
model_gate: true

# Our own MAVLink ids: auto is the vehicle's system id (1 until a vehicle is seen); component
# 191 is MAV_COMP_ID_ONBOARD_COMPUTER.
own_system_id: auto
own_component_id: 191

# Our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER) rate in Hz, so ground stations list us; 0: none.
heartbeat_hz: 1.0

# Which MAVLink messages carry events.
statustext: true
fdid_fault: true
# FDID_FAULT again inside a TUNNEL message (payload type 0xFD1D): ArduPilot drops message ids it
# does not know, but routes TUNNEL to the ground station (fdid.dialect.fault_from_tunnel decodes it).
fdid_fault_tunnel: true

# Ask the vehicle for the model's IMU rate (MAV_CMD_SET_MESSAGE_INTERVAL, then
# REQUEST_DATA_STREAM if that is refused or unanswered) when the stream is slower.
request_rate: true

# The slowest acceptable IMU rate in Hz; auto is 0.9 x the model's rate. Slower than this for
# rate_grace_s after a request, and the daemon says once (log, STATUSTEXT, a "stream" event)
# that it is NOT monitoring.
min_imu_rate_hz: auto
rate_window_s: 2.0
rate_grace_s: 3.0

# No IMU message for this long (or three typical gaps of a slow stream): the stream is lost.
imu_timeout_s: 1.0

# imu_source auto: how long to watch what the vehicle sends before choosing.
source_probe_s: 1.0

# Decode MAVLink 1 frames (older autopilots' telemetry ports); they are counted either way.
accept_mavlink1: true

# Back-off when the link is lost: the first retry after reconnect_min_s, doubling up to
# reconnect_max_s.
reconnect_min_s: 0.5
reconnect_max_s: 30.0

# UDP receive buffer in bytes (absorbs bursts and floods of other traffic).
udp_rcvbuf_bytes: 4194304

# Wake once a model window, not once a datagram: between two windows sleep until the data that
# completes the next one should have come (learnt from its arrivals), then read what the kernel
# kept. false: wake on every datagram (docs/daemon.md, "Reading at the models' pace").
pace_reads: true

# udpin: links reply (heartbeat, alerts) to the senders of a valid MAVLink frame, at most this
# many; the one heard from longest ago is dropped first.
max_peers: 8

# MAVLink 2 signing (docs/daemon.md): with a key, what fdid sends is signed and signed frames
# are checked; require: true drops unsigned and badly signed frames. Make a key with
# "fdid signing keygen FILE" and give it to the autopilot with "fdid signing send-key FILE".
signing:
  key_file: null
  require: false
  link_id: 1

# The vehicle's motor outputs (docs/daemon.md, "Motor outputs"): with an outputs bundle in
# MODELS/outputs/, it decides while SERVO_OUTPUT_RAW (port 0) or ACTUATOR_OUTPUT_STATUS come at
# the IMU's rate, and the IMU-only bundle whenever they do not (said once each way). channels:
# the outputs of motors 1, 2, 3, 4 (ArduPilot: the SERVOn with SERVOn_FUNCTION 33..36; PX4 Quad-X:
# main outputs 1-4); pwm_min_us/pwm_max_us: the ESCs' range (MOT_PWM_MIN/MAX; PX4 PWM_MAIN_MINn/
# MAXn); stale_s: older outputs at an IMU sample count as missing; request: ask the vehicle for
# them at the IMU's rate (MAV_CMD_SET_MESSAGE_INTERVAL, REQUEST_DATA_STREAM RC_CHANNELS);
# use: false runs the IMU-only bundle always.
motor_outputs:
  use: true
  channels: [1, 2, 3, 4]
  pwm_min_us: 1000
  pwm_max_us: 2000
  stale_s: 0.1
  request: true

# Bad input (CRC errors, junk bytes, implausible IMU values, IMU from other systems) is counted
# and logged at most this often, in seconds.
stats_log_s: 10.0

# The daemon's log lines a second (beyond a burst of 50); the rest are dropped and their number
# said in the next line. Errors always pass. 0: no bound.
log_lines_per_s: 20.0
