# vid2cad-fg default configuration. Precedence: this file < --config FILE < --set key=value.
# Every key is documented where it is defined; unknown keys in a user file are an error.

solver:
  method: fg                 # fg: the GTSAM factor graph of this project (paper F / a1-a4)
                             # paper-gd: the paper's objective by gradient descent from its
                             #   constant start; single-frame: b4/b5; single-frame-avg: b2/b3
  centre_term: angular       # angular: the ray distance divided by the depth along the ray
                             #   (times ray_ref_depth). The metric distance grows with depth
                             #   for the same centre error, so it pulls noisy objects towards
                             #   the cameras (closer and smaller: median scale -3 %, depth
                             #   -5 cm on `high`). ray -> angular, class / global avg. of F on
                             #   fresh seeds 500-559: high 60.5 / 62.3 -> 66.0 / 66.3 %,
                             #   mask2cad 36.5 / 38.0 -> 38.4 / 39.7; medium 500-539 91.3 /
                             #   89.5 -> 92.3 / 90.5; ODAM F1@0.25 up on all three. Real
                             #   layouts (seeds 9000-9009): high 90.6 -> 96.0, harsher 79.2
                             #   -> 77.2; model detections (100 rendered scenes) 49.9 / 56.1
                             #   -> 48.4 / 55.5 (bathtubs 39 -> 17 %)
                             # ray: point-to-ray distance in metres (the paper's kappa/beta terms
                             #   with the auxiliaries eliminated in closed form)
                             # paper: explicit per-frame kappa_i, beta_i variables (faithful mode)
                             # reprojection: built-in TriangulationFactorCal3_S2 on the centres
  ray_ref_depth: 2.5         # angular: the depth (metres) at which it equals the ray distance,
                             #   so a_t and robust.t keep their metric meaning there (1.5 and
                             #   4 were worse on high 300-329)
  use_box_term: true         # l_sb: CAD vertex-set box reprojection (paper a1/a3)
  use_scale_prior: true      # l_s: scale from recognition (paper a2/a3)
  use_symmetry: true         # symmetry-aware rotation term (paper a4)
  yaw_hypothesis_support: 0.05
                             # after the first solve, re-solve from the solution turned by
                             #   +-90 deg about the CAD up when at least this share of the
                             #   per-frame rotations (score-weighted) backs the turn, and keep
                             #   the lower cost: networks flip objects by 90 deg, and only the
                             #   box term of an elongated object tells the two (LM does not
                             #   cross between them). 0 = off. Class / global avg. of F, off ->
                             #   on: mask2cad seeds 100-159 37.9 / 42.7 -> 38.6 / 44.0 %, 0-29
                             #   28.7 / 32.0 -> 29.4 / 32.7; high 300-329 63.3 -> 64.8; medium
                             #   300-329 and real layouts (seeds 9000-9009) unchanged; model
                             #   detections (100 rendered scenes) 48.4 / 55.5 -> 48.6 / 55.8.
                             #   a4 on mask2cad 0-29: 37.9 -> 40.5 (support 0.01)
  yaw_hypothesis_aspect: 1.25
                             # ... only for objects whose footprint (CAD x by z extent times
                             #   the scale) is at least this elongated: the boxes of a square
                             #   one cannot tell the turn (the same accuracy as 1.0 on
                             #   mask2cad 0-29 and high 300-329, with fewer re-solves)
  image_units: normalized    # pixel residuals divided by image width/height (normalized: the
                             #   detection-API convention the paper's weights were tuned in) or
                             #   kept in pixels
  max_iterations: 100        # Levenberg-Marquardt iteration cap -> status max-iterations
  relative_error_tol: 1.0e-4 # LM stops when the relative cost decrease is below this (1e-5
                             #   and 1e-4 gave the same bench accuracy; 1e-4 is 30 % faster)
  absolute_error_tol: 1.0e-9 # ... or the absolute decrease is below this
  lambda_initial: 1.0e-3     # LM initial damping
  min_depth: 0.1             # metres: the paper's hard bound beta_i > 0.1 m
  near_clip: 0.05            # metres: box-term vertices nearer than this are projected at this
                             #   depth, so a partly-behind object gives a finite residual
  workers: 0                 # processes for solving objects in parallel; 0 = one per core
  parallel_min_frames: 1200  # below this many detections in total, solve in-process (a pool
                             #   costs more than it saves on small videos)
  covariance: false          # also report marginal covariances of (R, t, s)

weights:                     # term weights. The paper's (Sec. 4, grid-searched on Scan2CAD train)
                             # are a_t=20, a_kappa=3, a_R=0.1, a_sb=3: configs/paper.yaml restores
                             # them. The defaults below were grid-searched on 30 simulated videos
                             # of the `high` profile (seeds 100-129, disjoint from the bench's):
                             # class average 49.7 % -> 62.6 % there; a_s was then re-tuned on
                             # fresh seeds (high 200-259: 1 -> 0.3 took F from 50.3 % to 58.2 %;
                             # medium 200-239 76.6 -> 81.0; low 200-229 98.0 -> 98.6).
                             # benchmarks/bench.md compares both on every profile (rows F /
                             # F-paper, a4 / a4-paper).
  t: 7.0                     # a_t, translation term (metres); paper 20. 5 -> 7 after the
                             #   tracker changes, on procedural `high` (seeds 200-259: 60.0 ->
                             #   57.9 %), `medium` (200-239: 82.9 -> 83.3) and real-layout videos
                             #   (Scan2CAD scene0470/0339 with the ShapeNet CADs of
                             #   ../shared/data, seeds 9000-9009: high 83.1 -> 88.1, harsher
                             #   noise 58.7 -> 62.6); model detections 48.6 -> 50.4
  kappa: 3.0                 # a_kappa, centre term (image units); paper 3
  R: 1.0                     # a_R, rotation term (Frobenius norm); paper 0.1
  sb: 10.0                   # a_sb, box term (image units, per side); paper 3
  floor: 10.0                # a_f, support prior per detection of the object (metres; the
                             #   floor section). 2, 6, 20 gave the same within 1.4 points
                             #   (high seeds 300-329, 400-429; real layouts at harsher noise)
  manhattan: 10.0            # a_m, layout prior per detection of the object (sine of the yaw
                             #   from the wall direction; the manhattan section). 3 and 30
                             #   gave the same within 1.2 points (mask2cad 0-29, 100-159)
  s: 0.3                     # a_s, scale prior (scale units); the paper gives no value. Low:
                             #   per-frame scales share a per-object bias, so trust the boxes

robust:                      # Huber thresholds, in the units of each term; a small threshold
                             # behaves like the paper's L1 norm
  t: 0.01                    # metres
  kappa: 0.002               # image units (normalized: ~2.5 px at 1296 px width)
  R: 0.3                     # Frobenius (~12 degrees); larger errors (flips) count linearly
  sb: 0.004                  # image units
  s: 0.02                    # scale units
  floor: 0.02                # metres
  manhattan: 0.02            # sine of the yaw from the wall direction (~1 degree)

cad:
  vertex_count: 64           # convex-hull vertices kept for box reprojection (deterministic
                             #   farthest-point subsampling)

modal:
  border_margin: 2.0         # pixels: a modal box side this close to the image border is
                             #   truncated there and carries no information

degenerate:
  min_parallax_deg: 2.0      # below this largest angle between centre rays: no triangulation
  min_baseline: 0.02         # metres: camera centres spread less than this -> static camera

association:
  mode: auto                 # auto: tracking-by-detection, then 3D fragment merging (paper F)
                             # given: group detections by their track_id (upstream association)

track:                       # tracking-by-detection (vid2cad_fg/track/tracker.py)
  score_threshold: 0.2       # detections below this score are ignored (the paper's 0.2)
  min_iou: 0.2               # smallest 2D box IoU of a link to a track's predicted box
  max_centre_dist: 0.2       # largest centre distance of a link, fraction of the image diagonal
  max_gap: 8                 # frames a track may go undetected and still be continued
                             #   (5 -> 8, min_length 3 -> 2 with merge.min_detections 3: see
                             #   benchmarks/bench.md)
  min_length: 1              # tracks with fewer detections are dropped. 2 -> 1 (with
                             #   merge.verify and short_min_score 0.7), class avg. / ODAM
                             #   F1@0.25 of F: mask2cad seeds 0-99 39.6 / 0.666 -> 41.8 /
                             #   0.666, 100-199 39.4 / 0.675 -> 40.1 / 0.671; high 300-339
                             #   72.6 / 0.895 -> 73.9 / 0.894; medium 300-339 89.9 -> 90.1;
                             #   real layouts (seeds 9000-9009) high 95.0 -> 93.8, harsher
                             #   78.1 -> 79.1; model detections 54.1 -> 53.6. A single
                             #   detection joins a fragment in merging or stands alone if
                             #   confident (merge.short_min_score)
  min_mean_score: 0.3        # tracks with a lower mean detection score are dropped
  use_3d: true               # predict each track's box in a new frame by reprojecting its
                             #   running 3D estimate (handles camera motion), else last box
  class_switch: true         # also link a detection of another class than the track's
                             #   majority class (false: a strict class gate). Per-frame
                             #   networks confuse classes (chair / sofa, cabinet / table);
                             #   with a strict gate each confusion starts a track of its own
                             #   and its detections are lost to the object.
                             #   false -> true (cost 0.6, IoU 0.3), class avg. of F:
                             #   high seeds 300-329 44.1 -> 46.3 %, 400-429 61.8 -> 67.0,
                             #   medium 300-329 82.7 -> 88.0; model detections (40 held-out
                             #   rendered scenes) 43.2 -> 43.2
  class_switch_cost: 0.6     # ... at this extra link cost (1.0 gave the same as 0.6)
  class_switch_iou: 0.3      # ... and such a link needs at least this IoU with the track's
                             #   predicted box (0.5: high 400-429 63.8, 0.7: 62.2)

merge:                       # fragment merging: cluster per-track results in 3D, re-solve
  enabled: true
  t: 0.4                     # metres (the paper's 40 cm)
  r_deg: 40.0                # degrees
  s: 0.4                     # scale error |mean(s / s_ref) - 1|
  min_detections: 3          # merged objects with fewer detections are dropped (a short track
                             #   that joined no other fragment is most likely a false positive)
  short_min_score: 0.7       # ... unless their mean detection score reaches this (above 1:
                             #   drop them all). 0.6 -> 0.7 with track.min_length 1 (0.6 / 0.7
                             #   / 0.8, class avg. / F1@0.25: mask2cad 0-99 42.2 / 0.655, 41.8
                             #   / 0.666, 40.7 / 0.674; 100-199 40.3 / 0.653, 40.1 / 0.671,
                             #   40.0 / 0.687). Earlier, 2 -> 0.6, class avg. / ODAM F1@0.25
                             #   of F: mask2cad seeds 200-229 37.5 -> 41.3 % / 0.667 -> 0.671,
                             #   400-429 29.2 -> 32.0 / 0.591 -> 0.599; high 300-329
                             #   48.6 -> 50.0 / 0.806 -> 0.798, 400-429 69.1 -> 69.1 /
                             #   0.801 -> 0.790; medium 300-329 90.1 -> 95.0 / 0.950 -> 0.961;
                             #   real layouts (seeds 9000-9009) unchanged
  verify: true               # merge-and-verify (vid2cad_fg/track/verify.py): after the 3D
                             #   gates, join two same-class fragments with no shared frame when
                             #   one object solved from both fits each fragment's boxes about
                             #   as well as its own solution. The gates above compare poor
                             #   estimates of short fragments; the boxes are what the network
                             #   gets right. Off -> on, class avg. / ODAM F1@0.25 of F (track
                             #   min_length 2): mask2cad seeds 0-99 38.2 / 0.634 -> 39.6 /
                             #   0.666, 100-199 39.7 / 0.631 -> 39.4 / 0.675, 200-299 40.0 /
                             #   0.654 -> 39.6 / 0.680; high 300-339 71.6 / 0.841 -> 72.6 /
                             #   0.895; model detections (100 rendered scenes) 55.3 -> 54.1
  verify_radius: 3.0         # ... pairs whose box centres are within this many mean box
                             #   half-diagonals. 1.5 -> 3.0, class avg. / ODAM F1@0.25 of F:
                             #   real Scan2CAD rooms, harsh, seeds 9100-9159 52.2 / 0.715 ->
                             #   53.6 / 0.730 (3.5: 53.8), mask2cad 9100-9159 63.8 / 0.768 ->
                             #   64.2 / 0.787; procedural mask2cad 0-99 41.8 / 0.666 -> 41.4 /
                             #   0.677, 100-199 40.1 / 0.671 -> 40.3 / 0.677; model
                             #   detections 53.6 -> 54.7 (earlier, 1.0 against 1.5: 39.4 /
                             #   40.1 / 40.0 on mask2cad 0-99 / 100-199 / 200-299, 54.5 on the
                             #   model detections)
  verify_max_drop: 0.1       # ... joined when, on each fragment's frames, the joint box IoU is
                             #   at most this below the fragment's own (0.05: mask2cad 0-199
                             #   40.5 against 40.7 with min_length 1)
  reassign: true             # after verify, move each detection to the solved object whose
                             #   projection fits its box much better than its own object's,
                             #   and re-solve the objects that changed (track/reassign.py):
                             #   the tracker now and then links a neighbour's detection. Off
                             #   -> on (verify_radius 3.0), class avg. / F1@0.25 of F: real
                             #   rooms harsh 9100-9159 53.6 / 0.730 -> 54.9 / 0.734, mask2cad
                             #   9100-9159 64.2 / 0.787 -> 65.3 / 0.781; procedural mask2cad
                             #   0-99 41.4 / 0.677 -> 41.3 / 0.676; model detections 54.7 ->
                             #   54.3 (global 58.4 -> 58.5). Before verify instead: 54.0;
                             #   twice: 54.5 (real harsh)
  reassign_margin: 0.1       # ... when the other object's projection has at least this much
                             #   more box IoU (real harsh: 0.05 / 0.15 / 0.2 gave 55.3 / 54.7 /
                             #   54.5)
  priors_first: true         # method fg: apply the floor and manhattan priors to the per-track
                             #   results before clustering them (the priors make fragments of
                             #   one object agree), and again after. Class avg. of F, off -> on:
                             #   mask2cad seeds 0-29 34.5 -> 37.1 %, 100-159 39.5 -> 41.5,
                             #   200-229 48.5 -> 50.6; high 300-329 65.0 -> 65.8, 400-429 63.9
                             #   -> 62.4; medium 300-329 91.9 -> 92.4; real layouts unchanged;
                             #   model detections 53.1 -> 55.3

floor:                       # support prior: objects that stand on the floor have their lowest
                             # CAD point at the floor height (not in the paper; method fg only).
                             # Measured with the metric centre term (solver.centre_term=ray):
                             # Off -> on, class avg. of F: high seeds 300-329 46.3 -> 48.6 %,
                             # 400-429 67.0 -> 69.1, medium 300-329 88.0 -> 90.1; real
                             # Scan2CAD layouts at harsher noise (seeds 9000-9009) 67.0 -> 79.2;
                             # model detections (100 held-out rendered scenes) 48.4 -> 49.9.
                             # It costs about 20 % more solver work (15 x 40 medium video)
  enabled: true
  classes: [bathtub, bed, bookshelf, cabinet, chair, nightstand, sofa, table, trashbin]
                             # classes that stand on the floor
  tolerance: 0.3             # metres: only objects solved within this of the floor get it
  min_offset: 0.05           # metres: ... and those already this close are not re-solved
  relative_error_tol: 1.0e-2 # LM stopping rule of the re-solve, which starts at the first
                             #   solution (1e-4 and a 2 cm min_offset: 0.7 points more on
                             #   high 300-329, 1.4x the floor pass's cost)
  min_objects: 3             # fewer floor-class objects in the video: no floor estimate
  max_cost_increase: 1.0     # the prior is a hypothesis the object's own data may reject: a
                             #   re-solve with it is kept only when its data cost (all terms
                             #   but the priors and the scale prior) is at most this fraction
                             #   above the unconstrained solution's (.inf: always kept)
  max_up_deg: 20.0           # objects whose up axis is further than this from the world up
                             #   (estimated from all objects' CAD +y) are outliers to it

manhattan:                   # layout prior: furniture stands parallel to the room's walls, so
                             # its CAD x axis lies along one of four wall directions, estimated
                             # from the first solve (not in the paper; method fg only; solved
                             # in one pass with the floor section's prior, to its
                             # relative_error_tol, with its world up). Class / global avg. of
                             # F, off -> on: mask2cad seeds 0-29 29.4 / 32.7 -> 34.5 / 38.7 %,
                             # 100-159 38.6 / 44.0 -> 39.5 / 45.3, 200-229 44.0 -> 48.5; high
                             # 300-329 64.8 -> 65.0, 400-429 61.9 -> 63.9; medium 300-329 92.4
                             # -> 91.9; real layouts (seeds 9000-9009) high 96.0 -> 94.8,
                             # harsher 77.2 -> 78.5; model detections (100 rendered scenes)
                             # 48.6 / 55.8 -> 53.1 / 58.5
  enabled: true
  classes: [bathtub, bed, bookshelf, cabinet, nightstand, sofa, table]
                             # classes that stand along the walls (chairs turn freely)
  min_objects: 3             # fewer of them in the video: no wall estimate
  min_coherence: 0.2         # resultant length of their 4 x yaw, detection-weighted (1 = all
                             #   agree; n freely turned objects give about 1 / sqrt(n)): below
                             #   it, no prior. 0.4: 1.0-1.1 points less on mask2cad 100-159
                             #   and on the model's detections
  tolerance_deg: 45.0        # only objects solved within this of a wall direction get it
                             #   (45 = all of them; 30 lost 1.1 points on mask2cad 0-29)
  min_offset_deg: 1.0        # ... and those already this close are not re-solved for it
  max_cost_increase: 0.05    # as floor.max_cost_increase, for the layout prior (the smaller
                             #   of the two for an object re-solved with both)

paper_gd:                    # the paper's own optimiser (method paper-gd), a reference only
  iterations: 3000           # gradient steps per object
  learning_rate: 0.01        # step size (Adam)

single_frame:                # single-frame baselines (methods single-frame, single-frame-avg)
  score_threshold: 0.2       # with automatic association: keep detections above this (b3/b5)
  average_depth: 2.5         # metres: the class-average depth of b2/b3
  average_scale: {}          # class -> [sx, sy, sz] for b2/b3; classes not listed use the
                             #   simulator's class priors (vid2cad_fg/synth)

cad_vote:
  use_shape_code: true       # vote with the nearest cad_models[].code to each shape_code
                             #   when codes are present, else with cad_id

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
