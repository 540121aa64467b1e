# The motor-outputs bundle (issue "Motor outputs"; models/outputs/): the default recipe with the
# four motor commands (SERVO_OUTPUT_RAW / ACTUATOR_OUTPUT_STATUS, 0..1 of the PWM range, paired with
# each IMU sample) as channels beside the accelerometer and gyroscope. A loss contradicts the
# commands at once, so the classifier's evidence is trusted from its first window: the fault
# trigger fires on one window above its threshold (the thresholds, from validation normal flights
# only, are placed for that rule).
#   fdid train --config docs/recipes/outputs.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --namer-data data/campaigns/train-partial --namer-data data/campaigns/train-b \
#     --out data/checkpoints/outputs
data:
  channels: [accel, gyro, outputs]
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
