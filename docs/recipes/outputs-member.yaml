# A motor-outputs classifier to average with others (docs/learning_experiments.md §21-23): the
# outputs recipe on the same split, windows and normalisation (seed 0), the networks initialised
# and batched from the torch seed given on the command line. Only its classifier is used, so the
# autoencoder trains one epoch, there is no namer and no threshold campaign:
#   fdid train --config docs/recipes/outputs-member.yaml --torch-seed 3 \
#     --data data/campaigns/train --val-data data/campaigns/val-normal \
#     --out data/checkpoints/outputs-member4
# (outputs-member2.yaml and outputs-member3.yaml are this recipe with torch_seed 1 and 2.)
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
optim_autoenc:
  epochs: 1
namer:
  enabled: false
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
