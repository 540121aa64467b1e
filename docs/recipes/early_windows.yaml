# Section 9 of docs/learning_experiments.md: the default recipe with each fault window that ends
# within 150 ms of onset three times in the classifier's training set (not shipped):
#   fdid train --config docs/recipes/early_windows.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --out data/checkpoints/early
data:
  early_s: 0.15
  early_repeats: 2
