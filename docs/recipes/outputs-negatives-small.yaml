# A small motor-outputs classifier to average with two more (docs/learning_experiments.md §36):
# §25's small DCLNN (about a quarter of the shipped one's multiply-adds) trained with §26's
# hard-manoeuvre negatives, on the outputs recipe's split, windows and normalisation (seed 0),
# initialised and batched from the torch seed given on the command line. Only its classifier is
# used, so the autoencoder trains one epoch and there is no namer and no threshold campaign:
#   fdid train --config docs/recipes/outputs-negatives-small.yaml --torch-seed 0 --threads 1 \
#     --data data/campaigns/train --val-data data/campaigns/val-normal \
#     --negatives-data data/campaigns/train-normal --out data/checkpoints/neg-small-m0
# (seeds 0, 1, 2), each exported, then averaged in place of the base's classifier:
#   fdid average --models models/outputs --without-base --member M0 --member M1 --member M2 --out AVG
# and the thresholds placed on 48.4 h as in §36 (--thresholds-only AVG).
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
dclnn:
  lstm_units: 32
  dense: 64
  conv:
    filters: [24, 32, 48]
optim_autoenc:
  epochs: 1
namer:
  enabled: false
hard_negatives:
  count: 3000
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
