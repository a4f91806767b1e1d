"""The ground floor every stage stands on: the vocabulary (classes, symmetries), the in-memory
types of the interchange files (``Camera``, ``Detection``, ``DetectionSet``, ``Observation``,
``Scene``), rotation and camera geometry, the typed errors and the configuration.

Nothing here imports any other part of vid2cad_fg (checked by tests/test_layering.py).
"""
