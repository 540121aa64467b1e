# Section 10 of docs/learning_experiments.md: the default recipe with a second round of hard
# negatives (mine the 1000 most fault-like training normal windows again after the first
# round's 3 epochs, train 3 more on both rounds' windows):
#   fdid train --config docs/recipes/hard_negative_rounds.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --threshold-data data/campaigns/val-normal-b \
#     --out data/checkpoints/rounds
hard_negatives:
  rounds: 2
