# Weights tuned on the simulator (vid2cad-fg bench), a measured departure from the paper's
# weights in default.yaml. Use with: vid2cad-fg solve detections.json --config configs/tuned.yaml
#
# Tuned by grid search on 30 held-out videos of the `high` profile (seeds 100-129, given
# association; the committed bench uses seeds from 0): a_R in {0.1, 1, 3}, a_sb in {3, 10, 30},
# a_t in {5, 20}, centre term ray / reprojection. Class average 49.7 % -> 62.6 % (a4), and on
# the `medium` profile 85.9 % -> 90.3 % (20 videos). See benchmarks/bench.md for the rows
# F-tuned and a4-tuned next to the paper's weights.
weights:
  t: 5.0      # paper: 20
  R: 1.0      # paper: 0.1 -- the per-frame rotations matter more than the paper's weight says
  sb: 10.0    # paper: 3 (in normalized image units)
