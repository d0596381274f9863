"""Hand-eye calibration with a printed chessboard (paper Sec. 3.2, Park & Martin 1994).

The paper finds ``T_effector_sensor``, the wrist camera's pose in the
effector frame, "using the standard procedure for hand-eye calibration with
a printed chessboard pattern". The procedure, as a cell runs it:

1. the arm takes the camera to a few poses that look at a chessboard lying
   still in the cell, from different directions (rotations about at least two
   non-parallel axes: with one, AX = XB leaves the translation along that axis
   unobserved);
2. at each pose the controller's forward kinematics gives ``T_world_effector``
   and the camera image gives ``T_sensor_board`` (corners found and refined to
   subpixel, then ``cv2.solvePnP``);
3. ``cv2.calibrateHandEye`` with ``CALIB_HAND_EYE_PARK`` (Park & Martin's
   closed-form least squares on the Lie algebra of the motion pairs) solves
   AX = XB for X = ``T_effector_sensor``.

This module is standalone (numpy and OpenCV): the board, its image (the cell
renders it as a texture), the views' waypoints, the detection and the
solution. :meth:`taskpose.sim.cell.MujocoCell.calibrate_hand_eye` runs it in a
cell; a real cell can run the same functions on its own images.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .. import se3
from ..errors import InputError

__all__ = ["Chessboard", "HandEyeCalibration", "chessboard_image", "board_points", "detect_board",
           "calibration_views", "solve_hand_eye", "MIN_VIEWS"]

#: Fewest views the solution accepts: AX = XB needs two motions with non-parallel rotation axes,
#: i.e. three views; a few more average the detection noise.
MIN_VIEWS = 3


@dataclass(frozen=True)
class Chessboard:
    """A printed chessboard: ``inner`` corners (columns, rows), ``square`` side (m) and a white
    ``border`` (in squares) around the squares. One even and one odd count of squares (here
    10 x 7) make the pattern's orientation unambiguous, so corners come in one order."""

    inner: tuple = (9, 6)
    square: float = 0.018
    border: float = 1.0

    @property
    def squares(self) -> tuple:
        return self.inner[0] + 1, self.inner[1] + 1

    @property
    def size(self) -> tuple:
        """(width, height) m of the printed sheet, border included."""
        c, r = self.squares
        return (c + 2 * self.border) * self.square, (r + 2 * self.border) * self.square


def chessboard_image(board: Chessboard, px_per_square: int = 32) -> np.ndarray:
    """The printed sheet as a grey image (H, W) uint8, the top-left square black.

    Image column u runs along the board frame's +x, row v along its -y (the sheet as seen
    from above, x right, y up), as the cells map a texture on the face of a box."""
    c, r = board.squares
    b = int(round(board.border * px_per_square))
    img = np.full((r * px_per_square + 2 * b, c * px_per_square + 2 * b), 255, np.uint8)
    for i in range(r):
        for j in range(c):
            if (i + j) % 2 == 0:
                img[b + i * px_per_square:b + (i + 1) * px_per_square, b + j * px_per_square:b + (j + 1) * px_per_square] = 0
    return img


def board_points(board: Chessboard) -> np.ndarray:
    """(N, 3) m: the inner corners in the board frame (origin at the sheet's centre, x right,
    y up, z out of the sheet), in OpenCV's order: row by row from the top-left inner corner."""
    nc, nr = board.inner
    s = board.square
    x = (np.arange(nc) - (nc - 1) / 2.0) * s
    y = ((nr - 1) / 2.0 - np.arange(nr)) * s
    X, Y = np.meshgrid(x, y)
    return np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])


def detect_board(image, board: Chessboard, K, dist=None) -> np.ndarray | None:
    """``T_sensor_board`` (4, 4) from one image, or None when the board is not found.

    Corners from ``cv2.findChessboardCorners``, refined with ``cv2.cornerSubPix``; the pose
    from ``cv2.solvePnP`` (iterative, Levenberg-Marquardt). The corner order is checked against
    the board's one black top-left square, so a half-turned detection is reordered, not trusted.
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    size = tuple(int(v) for v in board.inner)
    found, corners = cv2.findChessboardCorners(gray, size, flags=cv2.CALIB_CB_ADAPTIVE_THRESH
                                               | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1),
                               (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4))
    corners = _oriented(gray, corners.reshape(-1, 2), size)
    obj = board_points(board)
    K = np.asarray(K, dtype=np.float64)
    d = np.zeros(5) if dist is None else np.asarray(dist, dtype=np.float64)
    ok, rvec, tvec = cv2.solvePnP(obj, corners, K, d, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        return None
    rvec, tvec = cv2.solvePnPRefineLM(obj, corners, K, d, rvec, tvec)
    T = np.eye(4)
    T[:3, :3] = cv2.Rodrigues(rvec)[0]
    T[:3, 3] = tvec.ravel()
    return T


def _oriented(gray, corners, size):
    """Corners in the board's order (:func:`board_points`), whichever corner OpenCV started from.

    First the handedness: seen from the front, the board's rows (x right) and columns (y up)
    make a right-handed pair in the image (u right, v down: step along a row × step down a
    column > 0); a grid read mirrored has its rows reversed. Then the end: the square beyond
    the first corner (away from the grid) is the black top-left one, not the white one
    diagonally opposite; a grid read from the other end is reversed."""
    nc, nr = size
    grid = corners.reshape(nr, nc, 2)
    step_c, step_r = grid[0, -1] - grid[0, 0], grid[-1, 0] - grid[0, 0]
    if step_c[0] * step_r[1] - step_c[1] * step_r[0] < 0:
        grid = grid[::-1]
    first = grid[0, 0]
    outside = first - 0.5 * (grid[0, 1] - first) - 0.5 * (grid[1, 0] - first)
    u, v = int(round(outside[0])), int(round(outside[1]))
    h, w = gray.shape
    if 0 <= u < w and 0 <= v < h and gray[v, u] > 127:  # white: the grid was read from the other end
        grid = grid[::-1, ::-1]
    return np.ascontiguousarray(grid.reshape(-1, 2))


def calibration_views(T_world_board, T_effector_sensor, n: int, rng, *, distance=(0.26, 0.34),
                      tilt_deg: float = 25.0, roll_deg: float = 30.0, yaw=0.0) -> list:
    """``n`` effector waypoints (4, 4) whose camera (by the nominal ``T_effector_sensor``) looks at
    the board's centre from ``distance`` m, tilted up to ``tilt_deg`` from the board's normal in
    every direction and rolled up to ``roll_deg`` about the optical axis; ``yaw`` (rad) turns the
    camera's image axes about the board normal (the hand's heading in the cell).

    The first view looks straight down; the others spread the tilt directions evenly (a golden
    angle apart) so that rotations about many axes enter AX = XB."""
    c = np.asarray(T_world_board, dtype=np.float64)[:3, 3]
    views = []
    golden = math.pi * (3.0 - math.sqrt(5.0))
    for k in range(int(n)):
        tilt = 0.0 if k == 0 else math.radians(tilt_deg) * math.sqrt(k / max(1, n - 1))
        azimuth = k * golden
        d = float(rng.uniform(*distance))
        roll = math.radians(roll_deg) * float(rng.uniform(-1.0, 1.0))
        # camera: z (optical axis) down at the board, tilted towards azimuth; x, y in the board plane
        R0 = np.diag([1.0, -1.0, -1.0])  # looking straight down: x along world x, y along -y
        Ry = se3.phi([0, 0, 0, *(tilt * np.array([-math.sin(azimuth), math.cos(azimuth), 0.0]))])[:3, :3]
        Rz = se3.phi([0, 0, 0, 0, 0, yaw])[:3, :3]
        R = Rz @ Ry @ R0 @ se3.phi([0, 0, 0, 0, 0, roll])[:3, :3]
        T_world_sensor = np.eye(4)
        T_world_sensor[:3, :3] = R
        T_world_sensor[:3, 3] = c - d * R[:, 2]
        views.append(T_world_sensor @ se3.invert(T_effector_sensor))
    return views


@dataclass(frozen=True)
class HandEyeCalibration:
    """The result of a calibration.

    T_effector_sensor : (4, 4) the solution
    views : int, views with the board found and used
    residual_t, residual_r : m, rad, RMS over views of the AX = XB loop closure: the board's
        world pose from each view (FK · X · T_sensor_board) against their mean
    error_t, error_r : m, rad, the solution's standard error, by the jackknife over the views
        (the spread of the leave-one-out solutions times sqrt(n - 1)): the calibration's
        reported error, which the cell's tests hold the true error to
    """

    T_effector_sensor: np.ndarray
    views: int
    residual_t: float
    residual_r: float
    error_t: float
    error_r: float

    def error_to(self, T_true) -> tuple:
        """(m, rad): translation and rotation error of the solution against ``T_true`` (4, 4)."""
        return (float(se3.translation_error(self.T_effector_sensor, T_true)),
                float(se3.rotation_error(self.T_effector_sensor, T_true)))


def solve_hand_eye(T_world_effector, T_sensor_board, *, source: str = "calibration") -> HandEyeCalibration:
    """X = ``T_effector_sensor`` from view pairs, by Park & Martin (``cv2.CALIB_HAND_EYE_PARK``).

    Parameters
    ----------
    T_world_effector : sequence of (4, 4), the controller's forward kinematics at each view
    T_sensor_board : sequence of (4, 4), the board's pose seen at each view
    source : named in the error when there are too few views

    Raises
    ------
    InputError : fewer than :data:`MIN_VIEWS` views, or the views' rotations about one axis only
    """
    A = [np.asarray(T, dtype=np.float64) for T in T_world_effector]
    B = [np.asarray(T, dtype=np.float64) for T in T_sensor_board]
    if len(A) != len(B):
        raise InputError(f"{len(A)} effector poses for {len(B)} board poses", path=source, field="views")
    if len(A) < MIN_VIEWS:
        raise InputError(f"{len(A)} views with the board found; the calibration needs at least {MIN_VIEWS}",
                         path=source, field="views")
    axes = [se3.phi_inv(se3.invert(A[0]) @ T)[3:] for T in A[1:]]
    axes = np.array([a / np.linalg.norm(a) for a in axes if np.linalg.norm(a) > 1e-3])
    if len(axes) < 2 or np.linalg.matrix_rank(axes, tol=0.05) < 2:
        raise InputError("the views turn the camera about one axis only; AX = XB leaves the "
                         "translation along it unobserved", path=source, field="views")
    X = _park(A, B)
    boards = [a @ X @ b for a, b in zip(A, B)]
    rt, rr = _spread(boards)
    n = len(A)
    loo = [_park(A[:i] + A[i + 1:], B[:i] + B[i + 1:]) for i in range(n)] if n > MIN_VIEWS else [X]
    et, er = _spread(loo)
    return HandEyeCalibration(X, n, rt, rr, et * math.sqrt(n - 1), er * math.sqrt(n - 1))


def _park(A, B) -> np.ndarray:
    R, t = cv2.calibrateHandEye([T[:3, :3] for T in A], [T[:3, 3] for T in A],
                                [T[:3, :3] for T in B], [T[:3, 3] for T in B], method=cv2.CALIB_HAND_EYE_PARK)
    X = np.eye(4)
    X[:3, :3] = R
    X[:3, 3] = t.ravel()
    return X


def _spread(poses) -> tuple:
    """(m, rad): RMS distance of the poses' translations and rotations from their mean."""
    from ..setups.marker import average_poses

    mean = average_poses(poses)
    t = np.array([T[:3, 3] for T in poses])
    rt = np.sqrt(np.mean(np.sum((t - t.mean(axis=0)) ** 2, axis=1)))
    rr = np.sqrt(np.mean([se3.rotation_error(T, mean) ** 2 for T in poses]))
    return float(rt), float(rr)
