# Section 6 of docs/learning_experiments.md: the default recipe plus 1000 hard negatives (three
# times each, 3 more classifier epochs). The shipped bundle was trained with it; its values are
# now the defaults, so `make models` gives the same ONNX files (its thresholds were re-chosen
# later with tools/rethreshold.py, as `make models` now chooses them; see models/README.md):
#   fdid train --config docs/recipes/hard_negatives_1000.yaml --data data/campaigns/train \
#     --val-data data/campaigns/val-normal --out data/checkpoints/hn1000
hard_negatives:
  count: 1000
  repeats: 3
  epochs: 3
