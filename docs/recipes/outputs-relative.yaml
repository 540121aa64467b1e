# The outputs recipe (docs/recipes/outputs.yaml) with the motor outputs taken relative to their
# level in each window (data.outputs_relative; fdid.windows.relative_to_window;
# docs/learning_experiments.md §27). A vehicle's hover command is its own: 0.40 of the PWM range
# on the simulated F450, 0.59 on ArduCopter SITL's quad, almost three of the F450's spreads
# apart, so a network that reads the level meets another vehicle's hover as something it never
# saw. Relative to the window, what a loss changes (one motor against the others, the
# collective's rise within the window) stays, and the level goes.
#   fdid train --config docs/recipes/outputs-relative.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --trim-threshold-data data/campaigns/val-normal-trim \
#     --namer-data data/campaigns/train-partial --namer-data data/campaigns/train-b \
#     --out data/checkpoints/outputs-relative
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
  outputs_relative: true
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
  trim_trigger: true
  trim_tau_s: 8.0
