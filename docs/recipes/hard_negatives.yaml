# The "candidate" recipe of docs/learning_experiments.md (not the shipped default): hard-negative
# mining, classifier windows to 0.8 s after onset at stride 2, 12 classifier epochs. Trained with
#   fdid train --config docs/recipes/hard_negatives.yaml \
#     --data data/campaigns/train --data data/campaigns/train-b --data data/campaigns/train-partial \
#     --data data/campaigns/train-normal \
#     --val-data data/campaigns/val-normal --val-data data/campaigns/val-normal-b --out DIR
data:
  classify_after_s: 0.8
  classify_stride: 2
optim_dclnn:
  epochs: 12
hard_negatives:
  count: 8000
  repeats: 3
  epochs: 3
