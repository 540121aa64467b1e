# The IMU-only path on the family of quads (docs/learning_experiments.md §18's default recipe)
# with the hard normal flight of 300 more family members as the classifier's negatives, 3000
# hard ones, as docs/recipes/family-hover-negatives.yaml does for the outputs path; a full loss
# of one motor once named is not revised to a partial loss of it (§32). An experiment (§34):
#   fdid train --config docs/recipes/family-imu-negatives.yaml --data data/campaigns/fam-train \
#     --val-data data/campaigns/fam-val-normal --negatives-data data/campaigns/fam-train-normal \
#     --out data/checkpoints/fam-imu-neg
data:
  channels: [accel, gyro]
  early_s: 0.15
  early_repeats: 2
decision:
  revise_loss_to_partial: false
hard_negatives:
  count: 3000
