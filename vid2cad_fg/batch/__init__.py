"""Many videos at once: ``vid2cad-fg batch``, resumable, on local processes or a Ray cluster.

* :mod:`.jobs` finds the videos of a batch input (a folder of videos or a list file) and the
  files each one depends on;
* :mod:`.records` hashes those files and the resolved configuration, and tells which outputs
  are up to date;
* :mod:`.work` processes one video (solve a detections.json, or detect + solve a scene
  folder) and returns its documents without writing anything;
* :mod:`.local` and :mod:`.ray_engine` run :func:`.work.process_job` over many videos;
* :mod:`.runner` ties them together: skip, dispatch, write atomically, report failures.
"""

from .jobs import Job, discover
from .runner import BatchReport, BatchSettings, run_batch
from .work import Outcome

__all__ = ["BatchReport", "BatchSettings", "Job", "Outcome", "discover", "run_batch"]
