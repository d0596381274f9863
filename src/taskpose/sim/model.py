"""The MuJoCo model of a task's cell, built from ``taskpose.parts`` (one source of geometry).

The cell: a table; the start stand with the part on it; the motor block the
part installs on (tasks 1-3) or the container (task 4); a gripper on a
position-servoed arm (six joints, stiff except across the jaws), whose jaws
are force driven and synchronised (pneumatic PGN-100); a wrist force sensor;
a wrist camera; an ArUco marker plate on the part's top face.

Physics settings follow the measurements in DESIGN.md (simulation notes):
1 ms steps, ``implicitfast``, Newton, elliptic cones, impratio 1, 10 noslip
iterations, stiff contacts (solimp widths 0.5-1 mm: narrower ones let the
pads creep under static friction, which broke the grip). Friction is Coulomb
with noslip, so a part grasped off stays off (no creep into alignment), which
is what the rubber pads do.
Collision geometry is convex pieces exact at holes and pins
(``taskpose.parts.collision``); every visual geom is in group 0, collision
geoms in group 3 (not rendered).

``build_xml(part, arm="ur5")`` builds the same cell on the paper's arm instead of
the slides: the UR5 of :mod:`taskpose.sim.ur5` (position servos with gravity
feed-forward, ``jointactuatorfrc`` torque sensors) with its base at
``CellLayout.arm_base``, the hand inside its flange body (``ur5_wrist_3_link``,
at ``tool0``, gravity compensated like the arm), and a ``home`` keyframe. The
default (``arm="slides"``) is the model the earlier shipped data were sampled on,
unchanged; the shipped task models now come from the UR5 cell.
"""
from __future__ import annotations

import io
import math
import re
from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..parts import part_color, part_mass, part_mesh, part_spec
from ..parts.catalog import DEFAULT_PART_VERSION
from ..parts.catalog import FlangedPart
from ..parts.collision import ConvexPiece, part_collision
from ..parts.fixtures import CONTAINER, container, motor_block, start_stand
from ..parts.gripper import PGN100, finger_pieces, finger_spec, housing_pieces, tcp_offset
from .calibration import finger_design

__all__ = ["CellLayout", "cell_layout", "build_xml", "compile_model", "MARKER_TEXTURE_PIXELS", "ARMS",
           "T_FLANGE_HAND", "ur5_base_pose", "ur5_home", "ur5_controller_xml"]

MARKER_TEXTURE_PIXELS = 256
#: The UR5 cell's marker texture: at 0.2 m the D415 sees 0.22 mm per pixel, about one texel of a
#: 256-pixel texture, whose edges then alias (detected tilts off by up to 0.06 degrees, varying
#: with where the marker lands in the image); 1024 texels per side keep the texture minified.
MARKER_TEXTURE_PIXELS_UR5 = 1024

# Contact settings (DESIGN.md: stiff, penetration 0.02-0.1 mm at 20-160 N)
_SOLREF_HARD = "0.002 1"
_SOLIMP_HARD = "0.95 0.99 0.0005 0.5 2"
#: The UR5 cell's metal and printed contacts: a higher impedance at first touch (0.98 against
#: 0.95), so a fit under a quasi-static load of 20 N overlaps by at most a tenth of its radial
#: clearance (motor cap 2's pin: 0.05 mm; tests/test_sim_handeye.py). Impedances of 0.999 and more
#: launched a seated part off its block under the same push.
_SOLIMP_FIT = "0.98 0.99 0.0005 0.5 2"
_SOLREF_PAD = "0.002 1"
_SOLIMP_PAD = "0.9 0.95 0.001 0.5 2"
# Rubber dome pads: Coulomb friction 1.0; a small torsional friction (patch radius ~1 mm)
# holds the part against inertia but lets contacts swing it about the pad axis.
_PAD_FRICTION = "1.0 0.001 0.0001"
# Swivel domes (motor cap 1's fingers): the insert turns on its pin, so only 0.08 mm of
# torsional friction (0.05 N m at the 600 N grip): enough to hold the cap against the carry's
# accelerations (about 0.02 N m), little enough that the block's contact turns it level.
_SWIVEL_FRICTION = "1.0 0.00008 0.0001"


@dataclass(frozen=True)
class CellLayout:
    """Where things are in the world frame of a cell (metres).

    stand : (3,) position of the start stand's frame (rail tops, centred)
    target : (3,) position of the installation target frame (block top / container floor)
    camera_offset : (3,) camera position in the effector frame
    camera_tilt : float, rad, camera tilt about the effector's x axis (towards the marker)
    camera_distance : float, m, marker-to-camera distance at the observation waypoints
    image : (width, height) pixels; fovy : degrees
    marker_size : float, m, black square side of the part's ArUco marker, printed on a plate
        (with a white quiet zone of ``marker_quiet`` x size per side) fixed on the part's top
    """

    stand: tuple
    target: tuple
    camera_offset: tuple = (0.0, -0.070, -0.030)
    camera_tilt: float = 0.0
    camera_distance: float = 0.10
    image: tuple = (400, 400)
    fovy: float = 32
    marker_size: float = 0.040
    marker_quiet: float = 0.12
    marker_id: int = 7
    start_height: float = 0.0
    #: ``arm="ur5"`` only: the UR5's base (DH frame 0, on its mounting face) in the world, m, and its
    #: turn about the world z (rad). Between the stand and the target (0.3 m apart along y), 0.4 m
    #: behind them: both about 0.43 m from joint 1's axis, mid-reach of the 0.85 m arm, and the
    #: turn pi puts shoulder_pan near 0 midway (the arm reaches along the base's -x at q = 0).
    arm_base: tuple = (0.0, 0.15, 0.0)
    arm_base_yaw: float = math.pi


#: The paper's wrist camera on the UR5 cell: an Intel RealSense D415's colour stream at 1280 x 720,
#: field of view 69.4 x 42.5 degrees (Intel RealSense D400 series datasheet, "RGB sensor FOV
#: (H x V)"; fy = 360 / tan(21.25 deg) = 925 px, square pixels). It views the marker from 0.20 m
#: (the fingers stay above the parts' bosses; the 40 mm marker spans 185 px).
D415_COLOR = {"image": (1280, 720), "fovy": 42.5, "camera_distance": 0.20}

#: The UR5 cell renders the marker views as a centred 448 x 448 window of the D415's image: a
#: second camera at the same pose with the same focal length (``roi_fovy``), so its pixels are
#: the full image's pixels (416..863, 136..583); it spans ±48 mm at 0.20 m around the marker
#: (the marker with its quiet zone reaches ±35 mm at its corners), and costs a fifth of the
#: full frame to render, read and noise. The chessboard views of the calibration use the full image.
MARKER_ROI_UR5 = 448


def roi_fovy(fovy: float, height: int, roi: int) -> float:
    """Vertical field of view (degrees) of a centred ``roi``-pixel window of a camera of
    ``fovy`` degrees over ``height`` pixels: the same focal length, fewer pixels."""
    f = 0.5 * height / math.tan(math.radians(fovy) / 2.0)
    return math.degrees(2.0 * math.atan(0.5 * roi / f))

#: The UR5 cell's calibration chessboard (``taskpose.sim.handeye``): its centre on the table,
#: beside the stand and the target, within the arm's reach.
BOARD_POSITION = (0.62, 0.15, 0.0)


def cell_layout(part: str, arm: str = "slides") -> CellLayout:
    """The layout of the cell of ``part``'s task on ``arm`` (the UR5's has the D415 camera)."""
    from dataclasses import replace

    s = part_spec(part)
    if isinstance(s, FlangedPart):
        stand_h = s.spigot_len + 0.02
        layout = CellLayout(stand=(0.40, 0.0, stand_h), target=(0.40, 0.30, 0.06))
    else:
        layout = CellLayout(stand=(0.40, 0.0, 0.024), target=(0.40, 0.30, CONTAINER.floor))
    return replace(layout, **D415_COLOR) if arm == "ur5" else layout


def _fmt(v):
    return " ".join(f"{float(x):.9g}" for x in np.ravel(v))


def _mesh_asset(name, vertices):
    return f'<mesh name="{name}" vertex="{_fmt(vertices)}"/>'


# Collision bits: which convex pieces may touch (contact pairs are the cost of a step).
ENV, PIN, BORE, GRIP = 1, 2, 4, 8
_BITS = {  # role -> (contype, conaffinity)
    "foot": (ENV, ENV), "flange": (0, PIN | GRIP), "flange_hole": (0, PIN | GRIP), "boss": (0, GRIP),
    "spigot": (0, ENV | BORE), "plate": (ENV, ENV | GRIP),
    "block": (ENV, ENV), "rail": (ENV, ENV), "pedestal": (ENV, ENV), "floor": (ENV, ENV), "wall": (ENV, ENV),
    "feature": (0, ENV | GRIP), "pin": (PIN, 0), "bore": (BORE, 0), "finger": (GRIP, ENV), "housing": (GRIP, ENV), "pad": (GRIP, ENV),
}


_FOOT_R = 0.002

#: Servo stiffness of the arm: lateral (y, across the jaws; N/m), along x and z (N/m),
#: rotational (N m/rad); damping near critical for the gripper's 1.85 kg.
LATERAL_STIFFNESS = 5.0e4
#: Parts whose finger flange is softer across the jaws (N/m): motor cap 2's bore chamfer
#: (2.5 mm) pushes the cap sideways into its bore within the install force limit.
LATERAL_STIFFNESS_PART = {"motor_cap_2": 3.0e4}
AXIAL_STIFFNESS = 2.0e6
ROTATIONAL_STIFFNESS = 3.0e3
ARM_JOINTS = ("arm_x", "arm_y", "arm_z", "arm_rz", "arm_ry", "arm_rx")


def _arm_actuators(lateral=LATERAL_STIFFNESS):
    out = []
    for name in ARM_JOINTS:
        kp = {"arm_x": AXIAL_STIFFNESS, "arm_y": lateral, "arm_z": AXIAL_STIFFNESS}.get(
            name, ROTATIONAL_STIFFNESS)
        inertia = 1.6 if name in ("arm_x", "arm_y", "arm_z") else 0.01
        kv = 2.0 * np.sqrt(kp * inertia)
        out.append(f'<position name="{name}" joint="{name}" kp="{kp:.6g}" kv="{kv:.6g}"/>')
    return out


def _feet(s):
    """Seat contacts of a flange: four small spheres inside its underside corners.

    A flat flange on a flat block touches at its supports; four spheres give
    the same seat (and the same pose) at a fraction of the contact pairs of the
    full flange pieces, which only meet the pin and the fingers.
    """
    if not isinstance(s, FlangedPart):
        return []
    sx, sy = s.flange_size
    if s.flange == "disc":
        sx = sy = s.flange_size[0] / np.sqrt(2.0)
    ex, ey = 0.5 * sx - 0.006, 0.5 * sy - 0.006
    z = s.bottom + _FOOT_R
    return [(x, y, z) for x in (-ex, ex) for y in (-ey, ey)]


def _as_box(v):
    """(center, half sizes) if the vertices are exactly the corners of an axis-aligned box, else None."""
    if len(v) != 8:
        return None
    lo, hi = v.min(axis=0), v.max(axis=0)
    corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
    d = np.abs(v[:, None, :] - corners[None]).max(axis=2)
    if not (d.min(axis=1) < 1e-12).all():
        return None
    return 0.5 * (lo + hi), 0.5 * (hi - lo)


#: The UR5 cell's collision bits: the flange seats on its face (block, stand rails and table),
#: instead of the slides cell's four spheres under it.
_BITS_UR5 = {**_BITS, "flange": (0, ENV | PIN | GRIP)}


def _pieces_xml(prefix, pieces, assets, geom_attrs, rgba=None, reuse=None, visual=False, bits_of=None):
    """Geoms of convex pieces (boxes as primitives); ``reuse``: visual copies of declared meshes;
    ``bits_of``: role -> (contype, conaffinity), default ``_BITS``."""
    out = []
    bits_of = bits_of or _BITS
    for k, p in enumerate(pieces):
        mname = f"{reuse or prefix}_{k}"
        bits = "" if visual else 'contype="{}" conaffinity="{}" '.format(*bits_of[p.role])
        vis = f' rgba="{_fmt(rgba)}"' if rgba is not None else ""
        gname = "" if reuse else f'name="{mname}" '
        box = _as_box(p.vertices)
        if box is not None:
            out.append(f'<geom {gname}type="box" pos="{_fmt(box[0])}" size="{_fmt(box[1])}" {bits}{geom_attrs}{vis}/>')
            continue
        if reuse is None:
            assets.append(_mesh_asset(mname, p.vertices))
        out.append(f'<geom {gname}type="mesh" mesh="{mname}" {bits}{geom_attrs}{vis}/>')
    return out


def _stl_bytes(mesh) -> bytes:
    buf = io.BytesIO()
    mesh.export(buf, file_type="stl")
    return buf.getvalue()


def build_xml(part: str, layout: CellLayout | None = None, arm: str = "slides",
              parts_version: int | None = None) -> tuple[str, dict]:
    """MJCF text of the cell for ``part`` and its asset files (name -> bytes).

    ``arm``: ``"slides"`` (six slides and hinges fixed to the world, the cell the earlier shipped data
    were sampled on) or ``"ur5"`` (:mod:`taskpose.sim.ur5`'s UR5 at ``layout.arm_base``, the
    gripper on its flange, a ``home`` keyframe); see :data:`ARMS`. ``parts_version``: the part's
    geometry (``taskpose.parts.part_spec``; version 2's features collide with the gripper; None:
    :func:`arm_parts_version`).
    """
    if arm not in ARMS:
        raise ValueError(f"arm must be one of {ARMS}, got {arm!r}")
    import cv2

    from ..setups.marker import MarkerSpec, marker_image, texture_side

    layout = layout or cell_layout(part, arm)
    parts_version = arm_parts_version(arm, parts_version)
    s = part_spec(part, parts_version)
    design = finger_design(part, arm)
    f = finger_spec(part, design)
    files = {}
    assets = []
    col = 'group="3"'
    vis = 'group="0" contype="0" conaffinity="0"'

    # marker texture (with its white quiet zone)
    spec = MarkerSpec(marker_id=layout.marker_id, size=layout.marker_size, quiet_zone=layout.marker_quiet)
    tex_px = MARKER_TEXTURE_PIXELS_UR5 if arm == "ur5" else MARKER_TEXTURE_PIXELS
    img = marker_image(spec, pixels=tex_px)
    ok, png = cv2.imencode(".png", np.dstack([img] * 3))
    files["marker.png"] = png.tobytes()
    assets.append('<texture name="marker" type="2d" file="marker.png"/>')
    assets.append('<material name="marker" texture="marker" texrepeat="1 1" specular="0" shininess="0" '
                  'reflectance="0"/>')
    files["part.stl"] = _stl_bytes(part_mesh(part, parts_version))
    assets.append('<mesh name="part_visual" file="part.stl"/>')
    color = np.append(part_color(part) / 255.0, 1.0)

    # --- part body
    ur5 = arm == "ur5"
    hard = _SOLIMP_FIT if ur5 else _SOLIMP_HARD
    part_geoms = _pieces_xml("part", part_collision(part, parts_version), assets,
                             f'{col} solref="{_SOLREF_HARD}" solimp="{hard}" friction="0.25 0.005 0.0001" '
                             'density="0" priority="1"', bits_of=_BITS_UR5 if ur5 else None)
    feet = [] if ur5 else _feet(s)
    part_geoms += [f'<geom name="foot_{k}" type="sphere" size="{_FOOT_R}" pos="{_fmt(p)}" contype="{ENV}" '
                   f'conaffinity="{ENV}" {col} solref="{_SOLREF_HARD}" solimp="{_SOLIMP_HARD}" '
                   'friction="0.25 0.005 0.0001" density="0" priority="1"/>' for k, p in enumerate(feet)]
    # the slides cell keeps its nominal plate (the earlier shipped data were sampled with it; its black
    # square is 0.18 % small, a 0.18 mm depth bias at 0.1 m); the UR5 cell's is exact
    half_tex = 0.5 * (texture_side(spec, tex_px) if arm == "ur5" else texture_side(spec))
    mass = part_mass(part, parts_version)
    mesh = part_mesh(part, parts_version)
    com = mesh.center_mass
    inertia = mesh.moment_inertia / mesh.volume * mass  # uniform density
    full = inertia[[0, 1, 2, 0, 0, 1], [0, 1, 2, 1, 2, 2]]
    part_xml = [
        '<body name="part" pos="0 0 0.5">',
        '<freejoint name="part_free"/>',
        f'<inertial pos="{_fmt(com)}" mass="{mass:.6g}" fullinertia="{_fmt(full)}"/>',
        f'<geom name="part_visual" type="mesh" mesh="part_visual" {vis} rgba="{_fmt(color)}"/>',
        f'<geom name="marker" type="box" size="{half_tex:.6g} {half_tex:.6g} 0.0001" pos="0 0 {s.top + 0.0001:.6g}" '
        f'material="marker" {vis}/>',
        f'<site name="part_marker" pos="0 0 {s.top + 0.0002:.6g}"/>',
        *part_geoms,
        '</body>',
    ]

    # --- fixtures
    table_attr = f'{col} contype="{ENV}" conaffinity="{ENV}" solref="{_SOLREF_HARD}" solimp="{hard}"'
    fix_attr = f'{col} solref="{_SOLREF_HARD}" solimp="{hard}" friction="0.25 0.005 0.0001"'
    fix_rgba = (0.55, 0.57, 0.6, 1.0)
    stand_xml = [f'<body name="stand" pos="{_fmt(layout.stand)}">',
                 *_pieces_xml("stand", start_stand(part), assets, fix_attr),
                 *_pieces_xml("stand_vis", start_stand(part), [], vis, rgba=(0.3, 0.3, 0.32, 1), reuse="stand",
                              visual=True),
                 '</body>']
    if isinstance(s, FlangedPart):
        target_pieces = motor_block(part)
    else:
        target_pieces = container()
    target_xml = [f'<body name="target" pos="{_fmt(layout.target)}">',
                  *_pieces_xml("target", target_pieces, assets, fix_attr),
                  *_pieces_xml("target_vis", target_pieces, [], vis, rgba=fix_rgba, reuse="target", visual=True),
                  '</body>']

    # --- gripper: mocap arm, compliant flange, hand with force sensor, two jaws
    L = tcp_offset(part, design=design)
    hx, hy, hz = PGN100.housing
    fingers, pad = finger_pieces(part, design)
    g_attr = f'{col} solref="{_SOLREF_HARD}" solimp="{hard}" friction="0.3 0.005 0.0001"'
    pad_friction = _SWIVEL_FRICTION if f.swivel else _PAD_FRICTION
    pad_attr = (f'{col} solref="{_SOLREF_PAD}" solimp="{_SOLIMP_PAD}" friction="{pad_friction}" condim="4" '
                'priority="2"')

    def finger_xml(side, extra=""):
        sign = 1.0 if side == "l" else -1.0
        body = []
        mirrored = [ConvexPiece(p.vertices * np.array([sign, 1.0, 1.0]), p.role) for p in fingers]
        body += _pieces_xml(f"finger_{side}", mirrored, assets, f'{g_attr} density="2700"')
        body += _pieces_xml(f"finger_{side}_vis", mirrored, assets, f'{vis} density="0"', rgba=(0.15, 0.15, 0.15, 1),
                            reuse=f"finger_{side}", visual=True)
        pos = np.array(pad["pos"]) * np.array([sign, 1.0, 1.0])
        ptype = pad["type"]
        body.append(f'<geom name="pad_{side}" type="{ptype}" pos="{_fmt(pos)}" size="{_fmt(pad["size"])}" '
                    f'contype="{GRIP}" conaffinity="{ENV}" {pad_attr} density="1100"/>')
        body.append(f'<geom type="{ptype}" pos="{_fmt(pos)}" size="{_fmt(pad["size"])}" {vis} '
                    'rgba="0.1 0.1 0.1 1"/>')
        axis = f"{sign:g} 0 0"
        # jaw, piston share and finger: 0.25 kg moving with each jaw (a body mass, so the wrist
        # sensor sees its inertia; joint armature would not be)
        drop = f.right_drop if side == "r" else 0.0
        return [f'<body name="finger_{side}" pos="0 0 {-L - drop:.6g}"{extra}>',
                f'<inertial pos="{sign * -(f.w + f.margin + 0.008):.6g} 0 {0.5 * f.length - f.tip:.6g}" mass="0.25" '
                'diaginertia="1e-4 1e-4 3e-5"/>',
                f'<joint name="jaw_{side}" type="slide" axis="{axis}" range="0 {PGN100.stroke:.6g}" '
                f'damping="{PGN100.grip_force / 2 / PGN100.closing_speed:.6g}" armature="0.001"/>',
                *body, '</body>']

    cam_quat = _quat_about_x(layout.camera_tilt)
    # the hand: on the slides (below), or on the UR5's flange (tool0: z out of the flange, so the
    # hand, z up, is turned half a turn about x); gravcomp: the arm's model-based feed-forward
    # carries the gripper, as UR's controller does with the payload set in the installation
    grav = ' gravcomp="1"' if ur5 else ""
    hand_xml = [
        f'<body name="hand" quat="0 1 0 0"{grav}>' if ur5 else '<body name="hand">',
        f'<inertial pos="0 0 {-hz / 2:.6g}" mass="{PGN100.mass:.6g}" diaginertia="1.2e-3 1.5e-3 1.2e-3"/>',
        '<site name="ft" pos="0 0 0"/>',
        f'<site name="tcp" pos="0 0 {-L:.6g}"/>',
        *_pieces_xml("housing", housing_pieces(part), assets, g_attr),
        f'<geom type="box" size="{hx / 2:.6g} {hy / 2:.6g} {hz / 2:.6g}" pos="0 0 {-hz / 2:.6g}" {vis} '
        'rgba="0.7 0.72 0.75 1"/>',
        f'<camera name="wrist_cam" pos="{_fmt(layout.camera_offset)}" quat="{_fmt(cam_quat)}" '
        f'fovy="{layout.fovy:.6g}"/>',
        *([f'<camera name="wrist_roi" pos="{_fmt(layout.camera_offset)}" quat="{_fmt(cam_quat)}" '
           f'fovy="{roi_fovy(float(f"{layout.fovy:.6g}"), layout.image[1], MARKER_ROI_UR5):.12g}"/>']
          if arm == "ur5" else []),
        *([f'<geom name="d415" type="box" size="0.0495 0.010 0.0115" '
           f'pos="{_fmt(np.asarray(layout.camera_offset) + (0.0, 0.0, 0.0115))}" {vis} rgba="0.2 0.2 0.22 1"/>']
          if arm == "ur5" else []),
        *finger_xml("l", grav), *finger_xml("r", grav),
        '</body>',
    ]
    gripper_xml = [
        # The arm: six position-servoed joints (x, y, z, then yaw, pitch, roll about the
        # effector origin). Stiff like a UR5 under position control, except across the jaws
        # (y), where the printed finger flange is compliant (like an RCC device), so chamfers
        # can push the part sideways into its bore.
        '<body name="arm" pos="0 0 0">',
        *[f'<joint name="arm_{a}" type="slide" axis="{v}" armature="0.01"/>'
          for a, v in (("x", "1 0 0"), ("y", "0 1 0"), ("z", "0 0 1"))],
        *[f'<joint name="arm_r{a}" type="hinge" axis="{v}" armature="0.001"/>'
          for a, v in (("z", "0 0 1"), ("y", "0 1 0"), ("x", "1 0 0"))],
        '<inertial pos="0 0 0" mass="0.05" diaginertia="1e-5 1e-5 1e-5"/>',
        *hand_xml,
        '</body>',
    ]
    arm_actuators = chr(10).join(_arm_actuators(LATERAL_STIFFNESS_PART.get(part, LATERAL_STIFFNESS)))
    if ur5:
        frag = _ur5_fragment(layout)
        site = f'<site name="{frag.site_name}" pos="0 0 0" quat="1 0 0 0" size="0.005"/>'
        if frag.body.count(site) != 1:
            raise RuntimeError("the UR5 fragment has no single tool0 site to mount the hand on")
        indent = frag.body.split(site)[0].rsplit("\n", 1)[-1]
        body = frag.body.replace(site, site + "".join("\n" + indent + line for line in hand_xml))
        gripper_xml = [body]
        arm_actuators = frag.actuator

    board_xml = []
    if ur5:  # the hand-eye calibration's printed chessboard, flat on the table
        from .handeye import Chessboard, chessboard_image

        board = Chessboard()
        ok, png = cv2.imencode(".png", np.dstack([chessboard_image(board)] * 3))
        files["chessboard.png"] = png.tobytes()
        assets.append('<texture name="chessboard" type="2d" file="chessboard.png"/>')
        assets.append('<material name="chessboard" texture="chessboard" texrepeat="1 1" specular="0" '
                      'shininess="0" reflectance="0"/>')
        bw, bh = board.size
        # the table's top as the camera sees it (the collision plane is not rendered)
        board_xml = [f'<geom name="table_visual" type="plane" size="1 1 0.01" rgba="0.52 0.52 0.5 1" {vis}/>',
                     f'<body name="chessboard" pos="{_fmt(BOARD_POSITION)}">',
                     f'<geom name="chessboard" type="box" size="{bw / 2:.6g} {bh / 2:.6g} 0.0002" pos="0 0 0.0002" '
                     f'material="chessboard" {vis}/>',
                     '<site name="chessboard" pos="0 0 0.0004"/>', '</body>']

    w, h = layout.image
    xml = f"""<mujoco model="taskpose_{part}">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" solver="Newton" cone="elliptic" impratio="1"
          noslip_iterations="10" iterations="50" ls_iterations="20" tolerance="1e-9"/>
  <size memory="20M"/>
  <visual>
    <global offwidth="{w}" offheight="{h}"/>
    <quality shadowsize="0" offsamples="4"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
  </visual>
  <asset>
    {chr(10).join('    ' + a for a in assets)}
  </asset>
  <worldbody>
    <geom name="table" type="plane" size="1 1 0.01" rgba="0.82 0.8 0.76 1" {table_attr}/>
    {chr(10).join(stand_xml)}
    {chr(10).join(target_xml + board_xml)}
    {chr(10).join(part_xml)}
    {chr(10).join(gripper_xml)}
  </worldbody>
  <equality>
    <joint name="jaw_sync" joint1="jaw_r" joint2="jaw_l" polycoef="0 1 0 0 0" solref="0.002 1"/>
  </equality>
  <actuator>
    <motor name="jaw_l" joint="jaw_l" ctrlrange="-{PGN100.grip_force:.6g} {PGN100.grip_force:.6g}"/>
    <motor name="jaw_r" joint="jaw_r" ctrlrange="-{PGN100.grip_force:.6g} {PGN100.grip_force:.6g}"/>
    {arm_actuators}
  </actuator>
  <sensor>
    <force name="ft_force" site="ft"/>
    <torque name="ft_torque" site="ft"/>
  </sensor>
</mujoco>
"""
    if ur5:
        xml = xml.replace("  </sensor>", frag.sensor + "\n  </sensor>")
        xml = xml.replace("  <actuator>", f"  <contact>{frag.contact}</contact>\n  <keyframe>\n"
                          f"{_ur5_home_key(layout)}\n  </keyframe>\n  <actuator>")
    return xml, files


def _quat_about_x(angle):
    return np.array([np.cos(angle / 2), np.sin(angle / 2), 0.0, 0.0])


def arm_parts_version(arm: str, parts_version: int | None = None) -> int:
    """The parts version of a cell on ``arm``: ``parts_version``, or when None the arm's own (the
    slides: version 1, the only one they have; the UR5: ``DEFAULT_PART_VERSION``)."""
    if parts_version is None:
        return 1 if arm == "slides" else DEFAULT_PART_VERSION
    return parts_version


@lru_cache(maxsize=None)
def compile_model(part: str, arm: str = "slides", parts_version: int | None = None):
    """The compiled ``mujoco.MjModel`` of ``part``'s cell with ``arm`` (cached per process;
    ``parts_version`` None: :func:`arm_parts_version`)."""
    import mujoco

    xml, files = build_xml(part, arm=arm, parts_version=arm_parts_version(arm, parts_version))
    return mujoco.MjModel.from_xml_string(xml, files)


# --- the UR5 arm (arm="ur5") ---------------------------------------------------------------------

#: The arms a cell can have: today's slides and hinges (the default), or the UR5 of :mod:`.ur5`.
ARMS = ("slides", "ur5")

#: The hand (effector frame: z up, away from the fingers) in the UR5's flange frame (tool0: z out
#: of the flange): half a turn about x, origins on the flange face.
T_FLANGE_HAND = np.diag([1.0, -1.0, -1.0, 1.0])


def ur5_base_pose(layout: CellLayout) -> np.ndarray:
    """``T_world_base`` (4, 4) of the UR5 in a cell of ``layout``."""
    c, s = math.cos(layout.arm_base_yaw), math.sin(layout.arm_base_yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:3, 3] = layout.arm_base
    return T


def _ur5_base_quat(layout):
    h = 0.5 * layout.arm_base_yaw
    return (math.cos(h), 0.0, 0.0, math.sin(h))


def _ur5_fragment(layout):
    """The UR5's MJCF fragment at the layout's base; its collision capsules meet the cell's fixed
    geometry (table, stand, block: the ENV bit) but not the gripper, the part or themselves."""
    from . import ur5

    frag = ur5.arm_mjcf(base_pos=layout.arm_base, base_quat=_ur5_base_quat(layout))
    body = re.sub(r'(<geom name="ur5_[^"]*_c\d+"[^>]*) group="3"/>',
                  rf'\1 group="3" contype="0" conaffinity="{ENV}"/>', frag.body)
    from dataclasses import replace

    return replace(frag, body=body)


def ur5_home(layout: CellLayout) -> np.ndarray:
    """The UR5's home joints (6,) rad: the hand 0.3 m above the start stand, tool down, in the
    usual elbow-up, wrist-down configuration (shoulder_lift in (-pi, 0), elbow > 0, wrist_2 < 0)."""
    from . import ur5

    T = np.eye(4)
    T[:3, 3] = np.asarray(layout.stand, dtype=np.float64) + (0.0, 0.0, 0.30)
    T_base_flange = np.linalg.inv(ur5_base_pose(layout)) @ T @ np.linalg.inv(T_FLANGE_HAND)
    sols = ur5.inverse_kinematics(T_base_flange)
    ok = [q for q in sols if -math.pi < q[1] < 0 and q[2] > 0 and q[4] < 0]
    if not ok:
        raise RuntimeError("no elbow-up, wrist-down UR5 solution above the stand")
    return min(ok, key=lambda q: float(np.abs(q).sum()))


def _ur5_home_key(layout):
    q = ur5_home(layout)
    # qpos: the part's free joint (at its body's default pose), the arm, then the two jaws
    return (f'    <key name="home" qpos="0 0 0.5 1 0 0 0 {_fmt(q)} 0 0" '
            f'ctrl="0 0 {_fmt(q)}"/>')


def ur5_controller_xml(layout: CellLayout, payload_mass: float, payload_com) -> str:
    """The arm model the UR5's controller computes with (inverse dynamics): the same arm at the
    same base, and the payload it is told about (a CB3 installation: a mass at a centre of
    gravity, ``payload_com`` (3,) m in the flange frame, no inertia)."""
    frag = _ur5_fragment(layout)
    site = f'<site name="{frag.site_name}" pos="0 0 0" quat="1 0 0 0" size="0.005"/>'
    payload = (f'<body name="payload" gravcomp="1"><inertial pos="{_fmt(payload_com)}" '
               f'mass="{float(payload_mass):.9g}" diaginertia="1e-9 1e-9 1e-9"/></body>')
    return f"""<mujoco model="ur5_controller">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast"><flag contact="disable"/></option>
  <worldbody>
{frag.body.replace(site, site + payload)}
  </worldbody>
  <actuator>{frag.actuator}</actuator>
</mujoco>
"""
