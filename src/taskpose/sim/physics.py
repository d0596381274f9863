"""The physics of a cell: its compiled MuJoCo model and state, read and set through named accessors.

What the robot program and the task logic ask of the simulator, and nothing
of either: the part's pose and velocity, the effector's pose, the jaws, the
contacts and what they touch (each geom's part and role), the friction the
attempt's variation scales, the finger tips' contacts the slides switch off
once the part is held, the state check, the wrist force sensor, and the wrist
camera (its images and its pose in the effector frame).

Contacts. Friction is Coulomb, rubber pads 1.0, with noslip: a part grasped off
stays off. The slides cell's finger tips (0.3-1 mm above the flange at the
canonical grasp) lose their contacts with the part's flange once the pads hold
it: there they would only add a rubber-creep artefact of the soft pad contacts.
The UR5 cell keeps them on for the whole attempt (its stiff contacts do not
creep; ``tip_contacts_after_grasp``).

The camera renders the scene (``MUJOCO_GL=egl``) with the visual geoms only and
adds sensor noise: N(0, ``pixel_noise``) grey levels per pixel and frame.
"""
from __future__ import annotations

import copy

import numpy as np

from ..parts import part_spec
from ..parts.catalog import FlangedPart
from ..setups.protocol import SetupFault
from .model import GRIP, MARKER_ROI_UR5, cell_layout, compile_model

__all__ = ["CellPhysics"]


def _R_from_quat(q):
    import mujoco

    R = np.empty(9)
    mujoco.mju_quat2Mat(R, np.asarray(q, dtype=np.float64))
    return R.reshape(3, 3)


def _quat_from_R(R):
    import mujoco

    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).ravel())
    return q


class CellPhysics:
    """The MuJoCo model and data of the cell of ``part`` on ``arm``, with named accessors.

    Each instance owns its model (an attempt switches contacts and scales friction on it).

    Parameters
    ----------
    part : str, the part's name (``taskpose.parts``)
    arm : "slides" or "ur5" (``model.ARMS``)
    parts_version : int, the part's geometry; the slides cell has version 1 only
    pixel_noise : float, grey levels, standard deviation of the camera's noise per pixel and frame

    Attributes
    ----------
    model : mujoco.MjModel; data : mujoco.MjData
    layout : model.CellLayout; spec : the part's spec (``taskpose.parts.part_spec``)
    part_geoms : (n,) int, the part's geoms; tip_geoms : (k,) int, those the finger bodies touch
    pad_geoms : (2,) int, the rubber pads (left, right)
    nominal_friction : (ngeom, 3) float, the compiled friction (what ``reset_friction`` restores)
    tip_contacts_after_grasp : bool, whether the finger tips keep their contacts with the part once
        it is held (UR5: yes; slides: only those with the boss or the plate)
    geom_roles : list of str, each geom's part and role, e.g. ``"part:spigot"``, ``"target:bore"``
    role_names : sorted list of the distinct roles
    penetration_trace : None, or a (roles, roles) float array the UR5's steps raise to the largest
        penetration (m) of every pair of roles (``role_names``); set it to zeros to record
    hand_eye_true : (4, 4) float, ``T_effector_sensor``: the camera's true pose in the effector
        (hand) frame, OpenCV axes (z forward, y down)
    grey_frames : bool, whether ``sensor_frames`` are grey (H, W) (the UR5's D415) or RGB (H, W, 3)
    """

    def __init__(self, part: str, *, arm: str = "slides", parts_version: int = 1, pixel_noise: float = 2.0):
        import mujoco

        self._mj = mujoco
        self.part = part
        self.arm_name = arm
        self.parts_version = parts_version
        self.pixel_noise = float(pixel_noise)
        self.layout = cell_layout(part, arm)
        self.spec = part_spec(part, parts_version)
        if arm == "slides":
            if parts_version != 1:
                raise ValueError("the slides cell has version-1 parts only; use arm='ur5'")
            self.model = copy.copy(compile_model(part))
        else:
            self.model = copy.copy(compile_model(part, arm, parts_version))
        self.data = mujoco.MjData(self.model)
        m = self.model
        self._ids = {
            "part": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "part"),
            "hand": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand"),
            "target": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "target"),
            "ft": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "ft"),
            "cam": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "wrist_cam"),
            "roi": mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, "wrist_roi"),  # -1: none (slides)
        }
        part_free = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "part_free")
        self._qadr_part = m.jnt_qposadr[part_free]
        self._vadr_part = m.jnt_dofadr[part_free]
        self._qadr_jaw = m.jnt_qposadr[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "jaw_l")]
        # part geoms the finger bodies may touch (the slides switch them off once the part is held)
        self.part_geoms = np.flatnonzero(m.geom_bodyid == self._ids["part"])
        self.tip_geoms = self.part_geoms[(m.geom_conaffinity[self.part_geoms] & GRIP) > 0]
        self._tip_affinity = m.geom_conaffinity[self.tip_geoms].copy()
        self.tip_contacts_after_grasp = arm != "slides"
        # friction of the pads and of the part (its priority makes its friction that of its contacts)
        self.pad_geoms = np.array([mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"pad_{s}") for s in "lr"])
        self.nominal_friction = m.geom_friction.copy()
        from ..parts.collision import part_collision

        roles = {f"part_{k}": p.role for k, p in enumerate(part_collision(part, parts_version))}
        self.geom_roles = self._roles_of_geoms()
        self.role_names = sorted(set(self.geom_roles))
        self._role_id = np.array([self.role_names.index(r) for r in self.geom_roles])
        self.penetration_trace = None
        # the tips on the boss (task 2) or the plate (task 4) keep their contacts on the slides too
        self._is_boss = np.array([roles.get(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g)), "") in
                                  ("boss", "plate") for g in self.tip_geoms], dtype=bool)
        T_e_cam = np.eye(4)
        T_e_cam[:3, :3] = _R_from_quat(m.cam_quat[self._ids["cam"]])
        T_e_cam[:3, 3] = m.cam_pos[self._ids["cam"]]
        self.hand_eye_true = T_e_cam @ np.diag([1.0, -1.0, -1.0, 1.0])
        self.grey_frames = arm != "slides"  # the UR5's D415 frames (sensor_frames)
        self._renderers = {}

    # ------------------------------------------------------------------ state
    @property
    def timestep(self) -> float:
        """s, the simulation step."""
        return self.model.opt.timestep

    def reset_data(self) -> None:
        """All state to the model's defaults (``mj_resetData``)."""
        self._mj.mj_resetData(self.model, self.data)

    def forward(self) -> None:
        """Derived quantities (poses, contacts, sensors) of the current state (``mj_forward``)."""
        self._mj.mj_forward(self.model, self.data)

    def check_state(self) -> None:
        """A NaN, infinite or exploding state (MuJoCo resets such a state itself and counts a
        warning) is a fault of the cell, not a failure of the task: raises ``SetupFault("nan_state")``."""
        d, W = self.data, self._mj.mjtWarning
        bad = sum(d.warning[w].number for w in (W.mjWARN_BADQPOS, W.mjWARN_BADQVEL, W.mjWARN_BADQACC))
        if bad or not (np.isfinite(d.qpos).all() and np.isfinite(d.qvel).all()) or np.abs(d.qvel).max() > 1e3:
            raise SetupFault("nan_state")

    # ------------------------------------------------------------------ bodies
    def part_pose(self) -> np.ndarray:
        """True ``T_world_model`` of the part (4, 4)."""
        d, i = self.data, self._ids["part"]
        T = np.eye(4)
        T[:3, :3] = d.xmat[i].reshape(3, 3)
        T[:3, 3] = d.xpos[i]
        return T

    def set_part_pose(self, T_world_model) -> None:
        """Put the part at ``T_world_model`` (4, 4) (its free joint; velocities and derived
        quantities unchanged until the next step or ``forward``)."""
        T = np.asarray(T_world_model, dtype=np.float64)
        q = self._qadr_part
        self.data.qpos[q:q + 3] = T[:3, 3]
        self.data.qpos[q + 3:q + 7] = _quat_from_R(T[:3, :3])

    def part_velocity(self) -> np.ndarray:
        """The part's free-joint velocity (6,): linear m/s (world), angular rad/s."""
        return self.data.qvel[self._vadr_part:self._vadr_part + 6].copy()

    def effector_pose(self) -> np.ndarray:
        """True ``T_world_effector`` (4, 4): the hand body, whose frame is the effector's."""
        d, i = self.data, self._ids["hand"]
        T = np.eye(4)
        T[:3, :3] = d.xmat[i].reshape(3, 3)
        T[:3, 3] = d.xpos[i]
        return T

    # ------------------------------------------------------------------ jaws
    def jaw_position(self) -> float:
        """m, the left jaw's opening travel (the jaws are synchronised)."""
        return self.data.qpos[self._qadr_jaw]

    def jaw_command(self) -> float:
        """N, the force commanded to each jaw now (> 0 closing)."""
        return self.data.ctrl[0]

    def set_jaw_command(self, force) -> None:
        """Command ``force`` (N, > 0 closing) to both jaws."""
        self.data.ctrl[:2] = force

    # ------------------------------------------------------------------ contacts and friction
    def set_tip_contacts(self, on: bool) -> None:
        """The finger tips' contacts with the part: all on (as compiled), or off but for those with
        the boss or the plate."""
        m = self.model
        if on:
            m.geom_conaffinity[self.tip_geoms] = self._tip_affinity
            return
        m.geom_conaffinity[self.tip_geoms] = self._tip_affinity & ~GRIP
        m.geom_conaffinity[self.tip_geoms[self._is_boss]] = self._tip_affinity[self._is_boss]

    def reset_friction(self) -> None:
        """Every geom's friction back to the compiled one (``nominal_friction``)."""
        self.model.geom_friction[:] = self.nominal_friction

    def scale_friction(self, k_pad, k_metal) -> None:
        """Scale the sliding friction of the pads by ``k_pad`` and of the part by ``k_metal``."""
        m = self.model
        m.geom_friction[self.pad_geoms, 0] *= k_pad
        m.geom_friction[self.part_geoms, 0] *= k_metal

    def pad_friction(self) -> np.ndarray:
        """(2,) the pads' sliding friction now."""
        return self.model.geom_friction[self.pad_geoms, 0].copy()

    def _roles_of_geoms(self) -> list:
        """Each geom's part and role, e.g. ``"part:spigot"``, ``"target:bore"``, ``"finger:pad"``."""
        from ..parts.collision import part_collision
        from ..parts.fixtures import container, motor_block, start_stand
        from ..parts.gripper import finger_pieces
        from .calibration import finger_design

        mj, m = self._mj, self.model
        pieces = {"part": part_collision(self.part, self.parts_version), "stand": start_stand(self.part),
                  "target": motor_block(self.part) if isinstance(self.spec, FlangedPart) else container(),
                  "finger_l": finger_pieces(self.part, finger_design(self.part, self.arm_name))[0]}
        pieces["finger_r"] = pieces["finger_l"]  # the mirror image, same pieces in the same order
        out = []
        for g in range(m.ngeom):
            name = mj.mj_id2name(m, mj.mjtObj.mjOBJ_GEOM, g) or ""
            body, _, k = name.rpartition("_")
            if body in pieces and k.isdigit():
                out.append(f"{body.split('_')[0]}:{pieces[body][int(k)].role}")
            elif name.startswith(("foot_", "pad_")):
                out.append(f"{'part' if name.startswith('foot') else 'finger'}:{name.split('_')[0]}")
            else:
                out.append(name or f"geom{g}")
        return out

    def trace_penetration(self) -> None:
        """Raise ``penetration_trace`` to the current contacts' penetrations (call after a step)."""
        d = self.data
        n = d.ncon
        if n:
            c = d.contact
            a, b = self._role_id[c.geom1[:n]], self._role_id[c.geom2[:n]]
            lo, hi = np.minimum(a, b), np.maximum(a, b)
            np.maximum.at(self.penetration_trace, (lo, hi), -c.dist[:n])

    def contacts(self) -> list:
        """The active contacts now: (role a, role b, penetration m (> 0: overlapping), normal force N),
        roles as ``"part:spigot"``, ``"target:bore"`` (see ``parts.collision`` and ``parts.fixtures``)."""
        mj, m, d = self._mj, self.model, self.data
        out, f = [], np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            mj.mj_contactForce(m, d, i, f)
            a, b = sorted((self.geom_roles[c.geom1], self.geom_roles[c.geom2]))
            out.append((a, b, float(-c.dist), float(f[0])))
        return out

    # ------------------------------------------------------------------ wrist force sensor
    @property
    def ft_site(self) -> int:
        """The force sensor's site id (its frame is the reading's)."""
        return self._ids["ft"]

    def force_world(self) -> np.ndarray:
        """(3,) N, the wrist force sensor's reading in the world frame (untared: the gripper's and
        the part's weight and inertia included)."""
        d = self.data
        R = d.site_xmat[self._ids["ft"]].reshape(3, 3)
        return R @ d.sensordata[:3]

    # ------------------------------------------------------------------ camera
    @property
    def has_marker_window(self) -> bool:
        """Whether the camera renders the marker in a centred window (the UR5's D415, ``model.MARKER_ROI_UR5``)."""
        return self._ids["roi"] >= 0

    @property
    def marker_window_fovy(self) -> float:
        """degrees, the marker window camera's vertical field of view (UR5 only)."""
        return float(self.model.cam_fovy[self._ids["roi"]])

    def render(self, window: str = "full"):
        """RGB (H, W, 3) uint8 image of the wrist camera: the whole image (``"full"``) or, on the
        UR5, the centred window the marker is detected in (``"marker"``)."""
        cam = self._ids["roi"] if window == "marker" and self._ids["roi"] >= 0 else self._ids["cam"]
        if cam not in self._renderers:
            w, h = self.layout.image if cam == self._ids["cam"] else (MARKER_ROI_UR5, MARKER_ROI_UR5)
            renderer = self._mj.Renderer(self.model, height=h, width=w)
            option = self._mj.MjvOption()
            option.geomgroup[:] = [1, 0, 0, 0, 0, 0]
            option.sitegroup[:] = [0, 0, 0, 0, 0, 0]
            self._renderers[cam] = (renderer, option)
        renderer, option = self._renderers[cam]
        renderer.update_scene(self.data, camera=cam, scene_option=option)
        return renderer.render()

    def sensor_frames(self, rng, n: int = 1, window: str = "full") -> list:
        """``n`` frames of the still scene as the camera delivers them (``window`` as in
        :meth:`render`): the rendered image with independent N(0, ``pixel_noise``) grey levels
        per pixel and frame drawn from ``rng`` (numpy Generator), uint8. The UR5's D415 frames are
        grey (H, W): the detectors convert to grey first, and the grey of three channels with
        independent noise has noise σ·|(0.299, 0.587, 0.114)| = 0.668 σ, drawn directly (a third
        of the cost); the slides' are RGB (H, W, 3)."""
        sigma = self.pixel_noise
        if not self.grey_frames:
            img = self.render(window).astype(np.float64)
            return [np.clip(np.rint(img + rng.normal(0.0, sigma, img.shape) if sigma else img), 0, 255)
                    .astype(np.uint8) for _ in range(n)]
        import cv2

        gray = cv2.cvtColor(self.render(window), cv2.COLOR_RGB2GRAY).astype(np.float32)
        frames = []
        for _ in range(n):
            noisy = gray + np.float32(0.668 * sigma) * rng.standard_normal(gray.shape, dtype=np.float32) \
                if sigma else gray
            frames.append(np.clip(np.rint(noisy), 0, 255).astype(np.uint8))
        return frames

    def close(self) -> None:
        """Free the renderers (a later ``render`` makes new ones)."""
        for renderer, _ in self._renderers.values():
            renderer.close()
        self._renderers = {}
