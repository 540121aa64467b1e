# The second classifier of docs/learning_experiments.md §26 (three of them are shipped, averaged):
# the outputs recipe on the same split, windows and normalisation (seed 0), initialised and batched
# from torch seed 1, trained with the same hard-manoeuvre negatives; averaged with the first
# (fdid average). Only its classifier is used, so the autoencoder trains one epoch and there is
# no namer and no threshold campaign:
#   fdid train --config docs/recipes/outputs-negatives-second.yaml --threads 1 \
#     --data data/campaigns/train --val-data data/campaigns/val-normal \
#     --negatives-data data/campaigns/train-normal --out data/checkpoints/outputs-negatives-second
# §36 trained three members by it (--torch-seed 0, 1 and 2) and averaged them without the base's;
# §37 averaged them with the base's (docs/recipes/outputs.yaml), and that is the shipped
# models/outputs/ classifier (make models).
torch_seed: 1
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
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
