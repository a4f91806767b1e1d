"""The scene priors (not in the paper): the floor plane and the wall directions estimated from
a first solve (:mod:`.floor_plane`, :mod:`.walls`), and the pass that offers each object the
support and layout factors (:mod:`..factors.floor`, :mod:`..factors.manhattan`) and keeps them
where they hold (:mod:`.scene_pass`)."""

from .scene_pass import accepted_priors, scene_prior_pass

__all__ = ["accepted_priors", "scene_prior_pass"]
