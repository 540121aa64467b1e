# The hover recipe on the family of quads (docs/recipes/outputs-hover.yaml,
# docs/learning_experiments.md §30) with hard normal flight of 300 more family members as the
# classifier's negatives, 3000 hard ones (as docs/recipes/outputs-negatives.yaml for the F450).
# §30 recorded the negatives with firmware_sim 0.3.0 and left out its 5 flights that touched the
# ground; 0.3.1's missions brake at the altitude floor, so a new recording needs no such step:
#   firmware-sim campaign --flights 300 --seed 6002 --duration 120 --kinds none \
#     --missions aggressive,velocity --vehicles family --out data/campaigns/fam-train-normal
#   fdid train --config docs/recipes/family-hover-negatives.yaml --data data/campaigns/fam-train \
#     --val-data data/campaigns/fam-val-normal --negatives-data data/campaigns/fam-train-normal \
#     --out data/checkpoints/fam-hover-neg
# models-family/outputs was trained so (without trim_statistic) and its thresholds chosen again
# with this recipe (fdid train ... --thresholds-only BUNDLE, §31): the networks do not see the
# trim, so training with this recipe gives the same networks.
data:
  channels: [accel, gyro, hover]
  early_s: 0.15
  early_repeats: 2
decision:
  fault_debounce_n: 1
  fault_debounce_m: 1
  slow_debounce_n: 3
  slow_debounce_m: 4
  trim_trigger: true
  trim_tau_s: 8.0
  # the trim's roll and pitch moments, not its highest motor: a heavy quad's held yaw is not a
  # weak motor (docs/learning_experiments.md §31)
  trim_statistic: roll_pitch
  # a full loss of one motor named stays named, never revised to a partial loss of that motor
  # (a small quad's windows after the loss read so for a few windows at +250 ms, §32)
  revise_loss_to_partial: false
hard_negatives:
  count: 3000
