"""taskpose.sampling: the paper's sampling procedure (Sec. 3.2, Algorithm 1) over a ``Setup``.

- ``setup``: the ``Setup`` protocol a cell implements (real or simulated)
- ``marker``: ArUco markers (make, detect, pose)
- ``procedure``: one attempt of Algorithm 1 and the teaching of T_marker_grasp
- ``log``: the crash-safe, resumable sample log
- ``runner``: many attempts in parallel processes (``collect_samples``)
- ``validate``: the controlled per-axis experiments of Fig. 1
- ``scripted``: ``ScriptedSetup``, a cell without physics (tests, reference)
"""
from .procedure import Attempt, attempt, run_attempt, teach_marker_grasp
from .runner import collect_samples, make_setup
from .setup import Check, Setup, SetupFault, StageOutcome

__all__ = ["Setup", "StageOutcome", "Check", "SetupFault", "Attempt", "attempt", "run_attempt",
           "teach_marker_grasp", "collect_samples", "make_setup"]
