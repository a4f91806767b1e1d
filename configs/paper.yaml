# The paper's weights exactly (Vid2CAD Sec. 4: a_t=20, a_kappa=3, a_R=0.1, a_sb=3, grid-searched
# on Scan2CAD train), its metric translation term, and none of what it does not have (the
# support and layout priors, the +-90 degree yaw re-solves). default.yaml departs from them
# (measured in benchmarks/bench.md, rows F-paper and a4-paper); this file restores them:
#   vid2cad-fg solve detections.json --config configs/paper.yaml
solver:
  centre_term: ray  # the paper's translation term: distance to the ray, in metres
  yaw_hypothesis_support: 0.0  # one solve from the data's rotation, no +-90 deg re-solves
weights:
  t: 20.0     # a_t, translation term (metres)
  kappa: 3.0  # a_kappa, centre term
  R: 0.1      # a_R, rotation term (Frobenius norm)
  sb: 3.0     # a_sb, box term (per side)
floor:
  enabled: false  # no support prior (not a term of the paper)
manhattan:
  enabled: false  # no layout prior (not a term of the paper)
