"""The test suite's numerical tolerances, one value per meaning (import them; no literals).

Behavioural thresholds (how close a noisy solve must land, how many objects a tracker may
lose) belong to each test; these are the tolerances of arithmetic, named by why two numbers
may differ at all.
"""

ROUNDING = 1e-12
"""Absolute: two float64 evaluations of one O(1) quantity a few operations apart (a rigid
inverse against the matrix inverse, a projector, a rotation applied two ways)."""

NUMERIC = 1e-9
"""Absolute: a float64 result of a longer computation (triangulation, iterative fits, a chain of
transforms) against its closed form, for values of order one to ten."""

FLOAT32 = 1e-6
"""Absolute or relative: a value that went through float32 or six-decimal text on the way (an
ONNX model's outputs, glTF buffers, OBJ vertices, resized-image coordinates)."""

JACOBIAN_RTOL = 1e-6
"""Relative: an analytic Jacobian against central differences (step about 1e-6)."""
