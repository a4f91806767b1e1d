# vid2cad-fg default configuration. Precedence: this file < --config FILE < --set key=value.
# One line of meaning per key (units, what it does); unknown keys in a user file are an error.
# The measurements that chose each value, and the commands that reproduce them:
# benchmarks/tuning.md.

solver:
  method: fg                 # fg: this project's factor graph (paper F / a1-a4); paper-gd: the
                             #   paper's objective by gradient descent; single-frame: b4/b5;
                             #   single-frame-avg: b2/b3
  centre_term: angular       # centre term: angular (ray distance over depth, times
                             #   ray_ref_depth), ray (point-to-ray metres), paper (explicit
                             #   kappa_i, beta_i) or reprojection (TriangulationFactor)
  ray_ref_depth: 2.5         # metres: the depth at which the angular term equals the ray distance
  use_box_term: true         # l_sb: CAD vertex-set box reprojection (paper a1/a3)
  use_scale_prior: true      # l_s: scale from recognition (paper a2/a3)
  use_symmetry: true         # symmetry-aware rotation term (paper a4)
  yaw_hypothesis_support: 0.05
                             # re-solve from the solution turned +-90 deg about up when this
                             #   score-weighted share of per-frame rotations backs it (0: off)
  yaw_hypothesis_aspect: 1.25
                             # ... only for footprints (CAD x by z extent times scale) at least
                             #   this elongated
  image_units: normalized    # pixel residuals divided by image width/height, or kept in pixels
  max_iterations: 100        # Levenberg-Marquardt iteration cap -> status max-iterations
  relative_error_tol: 1.0e-4 # LM stops when the relative cost decrease is below this
  absolute_error_tol: 1.0e-9 # ... or the absolute decrease is below this
  lambda_initial: 1.0e-3     # LM initial damping
  min_depth: 0.1             # metres: the paper's hard bound beta_i > 0.1 m
  near_clip: 0.05            # metres: box-term vertices nearer than this are projected at it
  workers: 0                 # processes solving objects in parallel; 0 = one per core
  parallel_min_frames: 1200  # from this many detections in total, solve in a pool; below, in-process
                             #   until the measured cost predicts > 1 s to go (pipeline.POOL_WORTH_S)
  covariance: false          # also report marginal covariances of (R, t, s)

weights:                     # term weights (paper's: a_t=20, a_kappa=3, a_R=0.1, a_sb=3;
                             # configs/paper.yaml restores them)
  t: 7.0                     # a_t, translation / centre-ray term (metres)
  kappa: 3.0                 # a_kappa, centre term (image units; centre_term paper/reprojection)
  R: 1.0                     # a_R, rotation term (Frobenius norm)
  sb: 10.0                   # a_sb, box term (image units, per side)
  floor: 10.0                # a_f, support prior per detection of the object (metres)
  manhattan: 10.0            # a_m, layout prior per detection (sine of the yaw off the wall)
  s: 0.3                     # a_s, scale prior (scale units)

robust:                      # Huber thresholds, in each term's units (small: like the paper's L1)
  t: 0.01                    # metres
  kappa: 0.002               # image units (normalized: ~2.5 px at 1296 px width)
  R: 0.3                     # Frobenius (~12 degrees); larger errors (flips) count linearly
  sb: 0.004                  # image units
  s: 0.02                    # scale units
  floor: 0.02                # metres
  manhattan: 0.02            # sine of the yaw from the wall direction (~1 degree)

cad:
  vertex_count: 64           # convex-hull vertices kept for box reprojection (farthest-point)

modal:
  border_margin: 2.0         # pixels: a modal box side this close to the border carries nothing

degenerate:
  min_parallax_deg: 2.0      # below this largest angle between centre rays: no triangulation
  min_baseline: 0.02         # metres: camera centres spread less than this -> static camera

association:
  mode: auto                 # auto: tracking-by-detection + 3D fragment merging (paper F);
                             #   given: group detections by their track_id

track:                       # tracking-by-detection (vid2cad_fg/associate/tracker.py)
  score_threshold: 0.2       # detections below this score are ignored (the paper's 0.2)
  min_iou: 0.2               # smallest 2D box IoU of a link to a track's predicted box
  max_centre_dist: 0.2       # largest centre distance of a link, fraction of the image diagonal
  max_gap: 8                 # frames a track may go undetected and still be continued
  max_unseen: 300            # ... not counting up to this many frames where its 3D estimate
                             #   projects out of view (behind the camera or outside the image;
                             #   not for a track below min_mean_score)
  min_length: 1              # tracks (or split parts) with fewer detections are dropped
  min_mean_score: 0.3        # tracks with a lower mean detection score are dropped
  min_relative_score: 0.0    # > 0: detections scoring below this times their track's
                             #   median score leave it (weak-in-track); 0: off
  use_3d: true               # predict a track's box by reprojecting its running 3D estimate
                             #   (else its last box); also splits tracks no static point explains
  class_switch: true         # also link detections of another class than the track's (at a cost)
  class_switch_cost: 0.6     # ... at this extra link cost
  class_switch_iou: 0.3      # ... with at least this IoU with the track's predicted box

merge:                       # fragment merging: cluster per-track results in 3D, re-solve
  enabled: true              # merge fragments (association auto only)
  t: 0.4                     # metres (the paper's 40 cm)
  r_deg: 40.0                # degrees
  s: 0.4                     # scale error |mean(s / s_ref) - 1|
  min_detections: 3          # merged objects with fewer detections are dropped ...
  short_min_score: 0.7       # ... unless their mean score reaches this (above 1: drop them all)
  verify: true               # join same-class fragments without a shared frame when one object
                             #   solved from both fits each one's boxes (merge/verify.py)
  verify_radius: 3.0         # ... pairs whose box centres are within this many mean half-diagonals
  verify_max_drop: 0.1       # ... joined when each fragment's box IoU drops at most this
  reassign: true             # move detections to the solved object whose projection fits their
                             #   box much better, re-solve both (merge/reassign.py)
  reassign_margin: 0.1       # ... at least this much more box IoU
  reassign_max_drop: 0.05    # ... undone when the receiving object's own boxes' mean IoU drops more
  priors_first: true         # method fg: apply the floor and layout priors to per-track results
                             #   before clustering them, and again after
  warm_start: true           # re-solve a merged cluster from the solution of its member with the
                             #   most detections (false: cold, from the data; merge/fragments.py)

online:                      # the online mapper (vid2cad_fg/online, docs/online.md; solve --online)
  min_detections: 2          # a track enters the estimator with at least this many detections,
                             #   once constrained: parallax (degenerate.*) or a predicted scale
  relinearize_threshold: 0.1 # iSAM2: relinearise a variable whose step exceeds this (rad, m, log)
  relinearize_skip: 10       # iSAM2: look for variables to relinearise every this many updates
  linearize_every: 8         # a live object's terms are re-linearised at its estimate (one
                             #   Gauss-Newton step) every this many frames, objects staggered
                             #   (one with n < 2x this detections: every n / 2 frames)
  window: 32                 # ... those of its last window to 2 x window detections; older
                             #   ones stay linearised where they left the window (bounded cost)
  max_new_per_frame: 1       # at most this many start solves (objects entering) per frame
  start_iterations: 5        # Levenberg-Marquardt iterations of an entering object's start solve
  merge: true                # merge a new or ended object into a matching one (merge.t, r_deg, s)

floor:                       # support prior (method fg; not in the paper): a floor object's
                             # lowest CAD point at the floor height
  enabled: true
  classes: [bathtub, bed, bookshelf, cabinet, chair, nightstand, sofa, table, trashbin]
                             # classes that stand on the floor
  tolerance: 0.3             # metres: only objects solved within this of the floor are offered it
  min_offset: 0.05           # metres: ... and those already this close are not re-solved
  relative_error_tol: 1.0e-2 # LM stopping rule of the prior re-solve (from the first solution)
  min_objects: 3             # fewer floor-class objects in the video: no floor estimate
  max_cost_increase: 1.0     # keep the prior only if the object's data cost (all terms but the
                             #   priors and the scale prior) grows at most this fraction (1e9:
                             #   always keep)
  max_up_deg: 20.0           # degrees: objects whose up axis is further from the world up are
                             #   outliers to its estimate

manhattan:                   # layout prior (method fg; not in the paper): an object's CAD x axis
                             # along one of the room's four wall directions (from the first solve)
  enabled: true
  classes: [bathtub, bed, bookshelf, cabinet, nightstand, sofa, table]
                             # classes that stand along the walls (chairs, displays, bins turn)
  min_objects: 3             # fewer of them in the video: no wall estimate
  min_coherence: 0.2         # resultant length of their 4 x yaw, detection-weighted: below it,
                             #   no prior (1 = all agree; n free objects give ~1 / sqrt(n))
  tolerance_deg: 45.0        # degrees: only objects solved within this of a wall are offered it
  min_offset_deg: 1.0        # degrees: ... and those already this close are not re-solved
  max_cost_increase: 0.05    # as floor.max_cost_increase, for the layout prior (an object offered
                             #   both: the smaller, then each prior alone)

cameras:                     # camera poses as variables (solve --refine-cameras; docs/refine.md):
                             # after the batch solve, every frame's pose and all objects in one
                             # graph; sigmas per axis, rotation in degrees, translation in metres
  refine: false              # solve the cameras with the objects (method fg only)
  model: drift               # drift: the given poses = true poses * a random walk * a per-frame
                             #   jitter (walk_*, jitter_*); odometry: priors at the given poses
                             #   (prior_*, drift_*) and between-factors (odometry_*); the online
                             #   mapper's per-frame chain is always odometry
  walk_rotation_deg: 0.35    # drift model: per-frame random-walk step of the relative motion
  walk_translation_m: 0.0115 #   (per axis; 0.6 deg / 2 cm RMS norm)
  jitter_rotation_deg: 0.29  # drift model: per-frame independent jitter of the given pose
  jitter_translation_m: 0.0058 #  (per axis; 0.5 deg / 1 cm RMS norm)
  prior_rotation_deg: 0.5    # prior at the given pose of the first frame (its pose noise) ...
  prior_translation_m: 0.01
  drift_rotation_deg: 5.0    # ... growing by this per frame (frame k: sqrt(prior^2 + k drift^2)),
  drift_translation_m: 0.15  #   so fast that past the first frames the odometry alone holds the
                             #   trajectory (the poses and their relative motions are one
                             #   trajectory: a tight prior on every pose counts it twice)
  odometry_rotation_deg: 0.5 # between-factor of consecutive frames at their given relative motion
  odometry_translation_m: 0.015
  floor_sigma_m: 0.2         # > 0: the floor height a variable of the joint solve, prior at the
                             #   batch's height with this sigma; 0: fixed at the batch's
  check_objects: true        # an object whose own terms' cost falls by less than min_improvement
  min_improvement: 0.1       #   in the joint solve keeps its batch pose, moved with its cameras
  rounds: 2                  # > 1: re-run association, merging and priors on the refined poses,
                             #   then solve jointly again, this many solves in all

paper_gd:                    # the paper's own optimiser (method paper-gd), a reference only
  iterations: 3000           # gradient steps per object
  learning_rate: 0.01        # step size (Adam)

single_frame:                # single-frame baselines (methods single-frame, single-frame-avg)
  score_threshold: 0.2       # with automatic association: keep detections above this (b3/b5)
  average_depth: 2.5         # metres: the class-average depth of b2/b3
  average_scale: {}          # class -> [sx, sy, sz] for b2/b3; others: core.classes.CLASS_SIZES

cad_vote:
  use_shape_code: true       # vote with the nearest cad_models[].code to each shape_code when
                             #   codes are present, else with cad_id

detect:                      # the ONNX per-frame detector (vid2cad_fg/detect)
  model: null                # .onnx file; null = the shipped default model in models/
  providers: [CPUExecutionProvider]  # onnxruntime execution providers, in order of preference
  intra_op_threads: 0        # onnxruntime intra-op threads; 0 = onnxruntime's default
  batch_size: 4              # images per inference call
  score_threshold: 0.3       # detections below this score are dropped
  nms_iou: 0.5               # class-wise NMS IoU, applied when the model does not do NMS
  max_detections: 50         # per image, after NMS

input:                       # reading a video for `vid2cad-fg detect` / `run`
  frames: 40                 # N frames spread uniformly over the video (the paper's 40)
  every: 0                   # > 0: take every k-th frame instead of N uniform ones
  strict_poses: false        # true: a ScanNet frame with a non-finite pose (-inf where tracking
                             #   was lost) is an error; false: such frames are skipped, named
                             #   in a warning
  match: auto                # TUM poses: time (nearest within time_tol), order (pose k for
                             #   image k), auto (time when the frame times overlap the
                             #   trajectory's, else order when the counts agree)
  time_offset: 0.0           # seconds added to the frame times before matching TUM times
  time_tol: 0.02             # seconds between a frame and its TUM pose, at most (TUM
                             #   associate.py's default)
