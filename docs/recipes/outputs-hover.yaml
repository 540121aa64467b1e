# The motor-outputs bundle with the commands less the hover command learnt in flight (issues
# "Motor outputs", "Any vehicle", "Against a real autopilot"; docs/learning_experiments.md §28):
# the shipped outputs recipe (docs/recipes/outputs.yaml) with the channel group `hover` in place of
# `outputs`. fdid.hover keeps a running mean of the four commands' mean while it is at least 0.2 of
# the PWM range (10 s time constant, as ArduPilot learns MOT_THST_HOVER) and takes it off each
# command row by row, in the daemon as in training: a vehicle's own hover level (0.40 on the
# simulated F450, 0.59 on ArduCopter SITL's quad) reads as zero, and the collective's distance from
# hover, which tells a loss from a hard manoeuvre, stays. The first second above 0.2 has no
# estimate: the IMU-only path decides there. Not shipped (§28): 5-40 times fewer false alarms on
# vehicles it never saw, but on the F450 test campaigns p95 167.6 against 130.4 ms and 4 false
# alarms against 2. Calibrate it with `fdid calibrate --normalisation base`.
#   fdid train --config docs/recipes/outputs-hover.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --namer-data data/campaigns/train-partial \
#     --namer-data data/campaigns/train-b --out data/checkpoints/outputs-hover
#   fdid export data/checkpoints/outputs-hover --out build/hover
#   fdid train --config docs/recipes/outputs-hover.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --trim-threshold-data data/campaigns/val-normal-trim --thresholds-only build/hover \
#     --out build/hover-r
data:
  channels: [accel, gyro, hover]
  early_s: 0.15
  early_repeats: 2
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
  trim_trigger: true
  trim_tau_s: 8.0
