# Section 6 of docs/learning_experiments.md as a full recipe: the default recipe plus 1000 hard
# negatives (three times each, 3 more classifier epochs). Not yet trained end to end:
#   fdid train --config docs/recipes/hard_negatives_1000.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --out data/checkpoints/hn1000
hard_negatives:
  count: 1000
  repeats: 3
  epochs: 3
