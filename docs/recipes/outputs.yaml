# The motor-outputs bundle (issue "Motor outputs"; models/outputs/): the default recipe with the
# four motor commands (SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS, 0..1 of the PWM range, paired with
# each IMU sample) as channels beside the accelerometer and gyroscope. A loss contradicts the
# commands at once, so the classifier's evidence is trusted from its first window: the fault
# trigger fires on one window above its threshold (the thresholds, from validation normal flights
# only, are placed for that rule). The fault windows of the first 150 ms after onset are in the
# classifier's set three times: a dev probe (docs/learning_experiments.md §17) found the diagonal
# pairs, whose commands barely move while the specific force halves, slowest in those windows.
# The slow trigger fires on 3 of the last 4 windows (not 6 of 8): the diagonal pairs' evidence
# sits between the two thresholds from the first windows, and a shorter debounce, whose threshold
# the same normal flights place higher (6.6 against 4.5), names them about 30 ms sooner
# (docs/learning_experiments.md §19).
#   fdid train --config docs/recipes/outputs.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --namer-data data/campaigns/train-partial --namer-data data/campaigns/train-b \
#     --out data/checkpoints/outputs
# The trim trigger (fdid/trim.py; docs/learning_experiments.md §24): a motor's command held above
# the others' for seconds, low-passed over 8 s, names a partial loss the classifier calls normal;
# its threshold also sees the normal flights of --trim-threshold-data data/campaigns/val-normal-trim
# (it runs no network, so 30 h more cost little; the other thresholds do not see them).
# The shipped bundle's thresholds were chosen again for the 3-of-4 rule without retraining (the
# networks do not depend on it): the same command with --thresholds-only data/checkpoints/outputs
# --out data/checkpoints/outputs-r (its namer campaigns are then not read).
# A fault is named once the class probabilities of the identification windows reach 0.6 (the
# default 0.7 waits longer): chosen on the dev campaigns for the shipped average of four, where
# it took the p95 delay from 72.8 to 60.0 ms and naming at +100 ms from 96.7 to 97.7 %, at 1 % more
# first alerts naming other motors than the lost ones (docs/learning_experiments.md §37, §38).
# A name once given is revised only to a class at 0.7: at 0.6 the windows of ArduCopter SITL's
# tumbling vehicle revised single-motor losses to triples (validation SITL flights, seed 5300:
# named at +300 ms 81.2 % against 96.9 %; §38); on dev it costs nothing but +100 ms 97.3 %.
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
  min_confidence: 0.6
  revise_confidence: 0.7
  trim_trigger: true
  trim_tau_s: 8.0
  # the torque trigger (fdid torque, after the gate) on 2 of 2 windows (learning_experiments §39)
  torque_debounce_n: 2
  torque_debounce_m: 2
  # the torque's residual weighs the fault classes when they name, for 0.3 s after the
  # trigger (learning_experiments §40)
  torque_naming: 0.03
  torque_naming_s: 0.3
