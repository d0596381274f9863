"""Each task's logic: how a cell judges the installation (Algorithm 1's SuccessfulInstall).

The verdict comes from the part's pose as the wrist camera measures it (the
marker, through forward kinematics and the hand-eye transform): the cell
passes that measured ``T_world_model`` in. The true pose only goes to the
diagnosis string (the sample log's ``diag`` column), never to the verdict.

- ``InstalledByMarker`` (tasks 1-3): the installed pose ``T_target_model``,
  compared with ``install_goal`` by eq. verif (``taskpose.sampling``).
- ``PlateInContainer`` (task 4): the plate's eight corners inside the container.
"""
from __future__ import annotations

import numpy as np

from .. import se3
from ..parts.fixtures import CONTAINER

__all__ = ["InstalledByMarker", "PlateInContainer"]


class InstalledByMarker:
    """Tasks 1-3: the installed pose of the part on its target, from the marker.

    Parameters
    ----------
    T_world_target : (4, 4) float, the target's frame (the block's top)
    install_goal : (4, 4) float, ``T_target_model`` of the part perfectly installed
    """

    criterion = "install_pose"

    def __init__(self, T_world_target, install_goal):
        self.T_world_target = T_world_target
        self.install_goal = install_goal

    def installed_pose(self, T_world_model) -> np.ndarray:
        """``T_target_model`` (4, 4) of the part at ``T_world_model`` (4, 4)."""
        return se3.invert(self.T_world_target) @ T_world_model

    def diagnosis(self, T_world_part) -> str:
        """The true pose's errors to the goal (m, rad), for the log: ``true_err_t=...;true_err_r=...``."""
        E = se3.invert(self.install_goal) @ se3.invert(self.T_world_target) @ T_world_part
        return (f"true_err_t={np.linalg.norm(E[:3, 3]):.6g};"
                f"true_err_r={se3.rotation_error(E[:3, :3], np.eye(3)):.6g}")


class PlateInContainer:
    """Task 4: the plate dropped into the container has come to rest inside it, from the marker.

    Parameters
    ----------
    T_world_target : (4, 4) float, the container floor's frame
    plate_size : (3,) float, m, the plate's box
    """

    criterion = "in_container"

    #: m/s, the true plate's speed below which the diagnosis calls it at rest
    AT_REST = 0.02

    def __init__(self, T_world_target, plate_size):
        self.T_world_target = T_world_target
        self.plate_size = plate_size

    def plate_inside(self, T_target_model) -> bool:
        """The plate's eight corners inside the container's inner volume.

        Tolerances cover the marker's measurement at 0.2 m (about 1 mm and 1 degree, so up to
        3 mm at the plate's far corners): 1 mm across the walls, 5 mm below the floor.
        """
        sx, sy, sz = self.plate_size
        corners = np.array([[x, y, z, 1.0] for x in (-sx / 2, sx / 2) for y in (-sy / 2, sy / 2)
                            for z in (-sz / 2, sz / 2)])
        p = (T_target_model @ corners.T).T[:, :3]
        ix, iy = CONTAINER.inner
        return bool((np.abs(p[:, 0]) <= ix / 2 + 1e-3).all() and (np.abs(p[:, 1]) <= iy / 2 + 1e-3).all()
                    and (p[:, 2] >= -5e-3).all() and (p[:, 2] <= CONTAINER.height).all())

    def in_container(self, T_world_model) -> bool:
        """SuccessfulInstall: the plate at ``T_world_model`` (4, 4) lies inside the container."""
        return self.plate_inside(se3.invert(self.T_world_target) @ T_world_model)

    def diagnosis(self, T_world_part, velocity) -> str:
        """The true plate's verdict, inside and at rest (``velocity`` (6,), linear first), for the
        log: ``true_inside=0|1``."""
        T_true = se3.invert(self.T_world_target) @ T_world_part
        return f"true_inside={int(self.plate_inside(T_true) and np.linalg.norm(velocity[:3]) < self.AT_REST)}"
