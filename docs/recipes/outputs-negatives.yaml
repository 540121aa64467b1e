# The outputs recipe (docs/recipes/outputs.yaml) with 10 h of hard normal flight as the
# classifier's negatives (docs/learning_experiments.md §26; not shipped yet): train-normal, the
# aggressive and velocity missions only, joins the "no fault" examples and the hard negatives'
# search, 3000 of them; the detector, the split and the thresholds do not see it.
#   firmware-sim campaign --flights 300 --seed 1010 --duration 120 --kinds none \
#     --missions aggressive,velocity --out data/campaigns/train-normal
#   fdid train --config docs/recipes/outputs-negatives.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --trim-threshold-data data/campaigns/val-normal-trim \
#     --namer-data data/campaigns/train-partial --namer-data data/campaigns/train-b \
#     --negatives-data data/campaigns/train-normal --threads 1 \
#     --out data/checkpoints/outputs-negatives
# §26's candidate averages it with docs/recipes/outputs-negatives-second.yaml (fdid average)
# and places the thresholds of the average on 48.4 h:
#   fdid train --config docs/recipes/outputs.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --threshold-data data/campaigns/val-normal-trim --thresholds-only AVERAGED_BUNDLE --out DIR
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
  trim_trigger: true
  trim_tau_s: 8.0
hard_negatives:
  count: 3000
