"""Reference methods the factor graph is measured against.

``paper_gd``: the paper's own objective (eq. 10 + eq. 9) by gradient descent from its constant
start. ``single_frame``: the paper's Mask2CAD single-frame baselines b2-b5.
"""
