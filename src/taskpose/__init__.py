"""taskpose: benchmark 6D object pose estimation by robotic task success.

Implements Hietanen et al., "Object Pose Estimation in Robotics Revisited":
a Nadaraya-Watson model of P(X=1|θ) over grasp displacements, the sampling
procedure that collects its samples, and the evaluation of pose estimators
by the success probability of the grasp they lead to.

Importing it changes nothing in the caller's process: the process-wide settings
the ``taskpose`` command runs with (numba's threading layer and vector width,
MuJoCo's EGL rendering) are applied by its entry points, see
:func:`taskpose.runtime.configure_process`.
"""

__version__ = "0.1.0"
