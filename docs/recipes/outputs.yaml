# The motor-outputs bundle (issue "Motor outputs"; models/outputs/): the default recipe with the
# four motor commands (SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS, 0..1 of the PWM range, paired with
# each IMU sample) as channels beside the accelerometer and gyroscope. A loss contradicts the
# commands at once, so the classifier's evidence is trusted from its first window: the fault
# trigger fires on one window above its threshold (the thresholds, from validation normal flights
# only, are placed for that rule). The fault windows of the first 150 ms after onset are in the
# classifier's set three times: a dev probe (docs/learning_experiments.md §17) found the diagonal
# pairs, whose commands barely move while the specific force halves, slowest in those windows.
#   fdid train --config docs/recipes/outputs.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --namer-data data/campaigns/train-partial --namer-data data/campaigns/train-b \
#     --out data/checkpoints/outputs
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
