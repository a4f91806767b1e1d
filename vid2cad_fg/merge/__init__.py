"""Merging, after the first solve: 3D clustering of per-track results, merge-and-verify of
fragments, reassignment of detections, and the merge steps that run them over a video's
problems and results (:mod:`.fragments`)."""
