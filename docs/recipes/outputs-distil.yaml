# The motor-outputs bundle distilled from an average of three classifiers (issue "Motor outputs";
# docs/learning_experiments.md §23): the outputs recipe (docs/recipes/outputs.yaml), whose
# classifier also learns the averaged bundle's probabilities beside the labels, on the same
# windows, so that one network of the shipped size keeps the average's accuracy at a third of
# its cost. The teacher: the outputs recipe's classifier and two more of the same recipe from
# other initialisations (outputs-member2.yaml, outputs-member3.yaml), averaged with fdid average
# (make models runs every step):
#   fdid train --config docs/recipes/outputs-distil.yaml --teacher build/teacher \
#     --data data/campaigns/train --val-data data/campaigns/val-normal \
#     --threshold-data data/campaigns/val-normal-b --namer-data data/campaigns/train-partial \
#     --namer-data data/campaigns/train-b --out data/checkpoints/outputs-distil
data:
  channels: [accel, gyro, outputs]
  early_s: 0.15
  early_repeats: 2
distil:
  weight: 0.7
  temperature: 1.0
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
