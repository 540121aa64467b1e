<?xml version="1.0"?>
<!--
  The fdid dialect: common.xml plus the messages of the fdid fault detection daemon.

  Message id 16100 is in a range that no dialect shipped with pymavlink uses (checked against
  pymavlink's all.xml and its includes; see tests/test_dialect.py). Regenerate the Python module
  with `python -m fdid.dialect.generate` after editing this file.
-->
<mavlink>
  <include>common.xml</include>
  <enums>
    <enum name="FDID_EVENT">
      <description>What an FDID_FAULT message reports (the alert log's "event" field).</description>
      <entry value="1" name="FDID_EVENT_ANOMALY">
        <description>The detector fired; the cause is not (yet) identified.</description>
      </entry>
      <entry value="2" name="FDID_EVENT_FAULT">
        <description>A cause was identified, or the identification changed.</description>
      </entry>
      <entry value="3" name="FDID_EVENT_CLEAR">
        <description>The IMU stream looks normal again; the previous event is over.</description>
      </entry>
      <entry value="4" name="FDID_EVENT_STREAM">
        <description>The IMU stream is too slow to monitor, was lost, or resumed.</description>
      </entry>
    </enum>
    <enum name="FDID_FAULT_KIND">
      <description>The kind of fault an FDID_FAULT message names.</description>
      <entry value="0" name="FDID_FAULT_KIND_NONE">
        <description>No fault (clear and stream events).</description>
      </entry>
      <entry value="1" name="FDID_FAULT_KIND_PROP_LOSS">
        <description>Loss of the propellers (or motors) in the motor bitmask.</description>
      </entry>
      <entry value="2" name="FDID_FAULT_KIND_PARTIAL">
        <description>Partial thrust loss of the motors in the motor bitmask.</description>
      </entry>
      <entry value="3" name="FDID_FAULT_KIND_UNKNOWN">
        <description>An anomaly whose cause could not be identified.</description>
      </entry>
    </enum>
    <enum name="FDID_MOTOR" bitmask="true">
      <description>Motors of a Quad-X frame (ArduPilot/PX4 numbering).</description>
      <entry value="1" name="FDID_MOTOR_1">
        <description>Motor 1, front right.</description>
      </entry>
      <entry value="2" name="FDID_MOTOR_2">
        <description>Motor 2, rear left.</description>
      </entry>
      <entry value="4" name="FDID_MOTOR_3">
        <description>Motor 3, front left.</description>
      </entry>
      <entry value="8" name="FDID_MOTOR_4">
        <description>Motor 4, rear right.</description>
      </entry>
    </enum>
  </enums>
  <messages>
    <message id="16100" name="FDID_FAULT">
      <description>A fault detection and identification event from an fdid daemon, one per event (not streamed). Sent by the companion computer to the autopilot and the ground stations.</description>
      <field type="uint64_t" name="time_usec" units="us">Vehicle time of the event (the IMU timestamp of the window that raised it).</field>
      <field type="uint64_t" name="onset_time_usec" units="us">Vehicle time of the first window of this event above the threshold; 0 if not applicable.</field>
      <field type="float" name="score">Anomaly score (Mahalanobis distance of the reconstruction error); NaN if not applicable.</field>
      <field type="float" name="threshold">Anomaly threshold the score is compared with; NaN if not applicable.</field>
      <field type="float" name="confidence">Classifier confidence in the named fault, 0..1; NaN if not applicable.</field>
      <field type="float" name="imu_rate" units="Hz">Measured rate of the IMU stream the daemon monitors.</field>
      <field type="uint16_t" name="event_seq">Sequence number of this event since the daemon started, so receivers can drop the copies that reach them over several links.</field>
      <field type="uint8_t" name="target_system">System id of the vehicle the event is about (0: not known).</field>
      <field type="uint8_t" name="event" enum="FDID_EVENT">Event type.</field>
      <field type="uint8_t" name="kind" enum="FDID_FAULT_KIND">Fault kind.</field>
      <field type="uint8_t" name="motors" enum="FDID_MOTOR" display="bitmask">Motors named by the fault (motor n is bit n-1).</field>
    </message>
  </messages>
</mavlink>
