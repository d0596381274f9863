"""Parts version 2 (issue 16, item 1): one-sided features a depth sensor sees, the mechanics of version 1.

What is checked, part by part (motor cap 1, motor frame, motor cap 2):

- version 1 is the earlier geometry, byte for byte (hashes of the mesh arrays taken before version 2
  existed), and version 2 the default;
- version 2's meshes are watertight single solids that contain version 1's (nothing removed) and
  whose specification differs only in ``features``;
- the dataset's symmetry finder (``dataset.models.discrete_symmetries``) finds none at the dataset's
  tolerance, and none even at 1.5 mm, where it finds version 1's half turn about z;
- the features stand on the flange top, below the boss top, off the holes, away from the fixtures,
  and out of the space the fingers, pads and housing sweep over the task's whole grasp sampling range
  (on the approach, while closing and opening, and landing on the boss top when a jaw is off by more
  than its opening margin);
- in a rendered depth image at a dataset viewpoint the true pose and its half turn about the grasp z
  axis (and about x; motor cap 2 also turned by 30 and 60 degrees) differ by more than 3 mm over at
  least ``N_PIXELS`` pixels, and the shared hypothesis verification's support (``estimators.verify``)
  ranks the true pose clearly above the half turn, where on version 1 it cannot.
"""
import hashlib
import itertools
from dataclasses import replace

import numpy as np
import pytest
from manifold3d import Manifold

from taskpose.dataset.surface import sample_mesh_cloud
from taskpose.dataset.camera import D415_848x480, depth_to_points
from taskpose.dataset.models import discrete_symmetries
from taskpose.dataset.noise import apply_noise
from taskpose.dataset.render import Renderer, SceneObject
from taskpose.dataset.scenes import look_at
from taskpose.errors import InputError
from taskpose.estimators.verify import rotation_about, support
from taskpose.parts import catalog
from taskpose.parts.catalog import (DEFAULT_PART_VERSION, FEATURES_V2, PART_NAMES, export_ply, feature_mesh,
                                    part_mass, part_mesh, part_spec)
from taskpose.parts.fixtures import installed_offset, motor_block, start_stand
from taskpose.parts.gripper import PGN100, finger_pieces, finger_spec, housing_pieces, tcp_offset
from taskpose.parts.shapes import from_trimesh
from taskpose.se3 import phi
from taskpose.tasks import load_task

FLANGED = ("motor_cap_1", "motor_frame", "motor_cap_2")
TASK = {"motor_cap_1": "task1", "motor_frame": "task2", "motor_cap_2": "task3"}

# sha256 of float64 vertices + int64 faces of part_mesh(name) before version 2 existed (git HEAD of
# the parts without versions); the cells, the dataset and the task models were made from these.
V1_SHA256 = {
    "motor_cap_1": "5edb69fcdcf6381fe72b1b82523a9a4abf06a135f83e26fd39d4d475c07a9da4",
    "motor_frame": "b953d1f29e21133a46bd24b85b9e265d573e49ffb803cc3e6c62c2b1bda8dc02",
    "motor_cap_2": "0311c8d5fc83108d889107413932ca2026c1b8887aecc8b08a8e05744c88eac5",
    "faceplate": "afe0f9455bda92c942a621553936fc884701ee0f8009a535242424bf95fbf3cc",
}

#: Pixels over which the true pose and the flip must differ by more than 3 mm in depth. At the
#: dataset's mid working distance (0.55 m; scenes: 0.3-0.8 m) a D415 pixel (fx = 665.5 px at
#: 848 x 480) spans 0.83 mm, 1.46 px/mm^2. The shared verification keeps a method's pose unless a
#: flip explains 5 % more keypoints: about 45 of the ~900 a cap shows at the feature stage's 3-4 mm
#: keypoint voxel, i.e. 45 x (3.2 mm)^2 ~ 460 mm^2 of changed surface, ~670 px seen head on. 600 px
#: asks for that much; version 1's 1 mm hole difference changes 26-144 px (seen through the holes).
N_PIXELS = 600
#: Viewpoints (azimuth, elevation in degrees; 0.55 m) inside the dataset's range (35-88 degrees
#: elevation): the camera on the +y side, where the largest features are, and on the -y side.
VIEWS = ((30.0, 60.0), (210.0, 70.0))


def _digest(mesh):
    return hashlib.sha256(np.ascontiguousarray(mesh.vertices, dtype=np.float64).tobytes()
                          + np.ascontiguousarray(mesh.faces, dtype=np.int64).tobytes()).hexdigest()


def s2_lugs(name):
    """Version 2's fixing lugs of ``name`` (the features in the flange's plane)."""
    return [f for f in part_spec(name, 2).features if f.in_flange]


def _top_features(name):
    """Manifold of version 2's features that stand on the flange's top face."""
    solids = [catalog._feature_solid(f) for f in part_spec(name, 2).features if not f.in_flange]
    out = solids[0]
    for x in solids[1:]:
        out = out + x
    return out


def _bounds(solid):
    """(2, 3) lower and upper corners of a manifold's bounding box."""
    return np.asarray(solid.bounding_box(), dtype=np.float64).reshape(2, 3)


def _mesh_of(solid):
    import trimesh

    m = solid.to_mesh()
    return trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts), process=False)


# --- version 1 unchanged, API -------------------------------------------------------------------------

@pytest.mark.parametrize("name", PART_NAMES)
def test_version_1_is_the_earlier_geometry_and_version_2_the_default(name):
    assert DEFAULT_PART_VERSION == 2
    assert _digest(part_mesh(name, 1)) == V1_SHA256[name]
    assert _digest(part_mesh(name)) == _digest(part_mesh(name, 2))
    assert part_spec(name) is part_spec(name, 2)
    assert getattr(part_spec(name, 1), "features", ()) == ()


@pytest.mark.parametrize("name", PART_NAMES)
def test_version_2_spec_differs_in_features_and_lead_ins(name):
    s1, s2 = part_spec(name, 1), part_spec(name, 2)
    if name == "faceplate":  # the Cranfield faceplate stays
        assert s2 == s1 and _digest(part_mesh(name, 2)) == V1_SHA256[name] and FEATURES_V2[name] == ()
        return
    lead_ins = {"hole_chamfer": s1.hole_chamfer, "spigot_chamfer": s1.spigot_chamfer}
    assert len(s2.features) >= 2 and replace(s2, features=(), **lead_ins) == s1
    assert s2.hole_chamfer <= s1.hole_chamfer and s2.spigot_chamfer <= s1.spigot_chamfer
    for f in s2.features:
        assert f.imitates and f.add


def test_unknown_version_is_an_input_error():
    for bad in (0, 3, "2", True):
        with pytest.raises(InputError):
            part_mesh("motor_cap_1", bad)
        with pytest.raises(InputError):
            part_spec("motor_cap_1", bad)
    with pytest.raises(InputError):
        feature_mesh("motor_cap_1", "no_such_feature")
    assert feature_mesh("faceplate") is None


def test_export_ply_version_2(tmp_path):
    import trimesh

    p = tmp_path / "obj_000002.ply"
    export_ply("motor_frame", p, version=2)
    m = trimesh.load(p)
    assert np.allclose(m.extents, part_mesh("motor_frame", 2).extents * 1000.0, atol=1e-3)
    assert part_mass("motor_frame", 2) > part_mass("motor_frame", 1)


# --- version 2 meshes ------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", FLANGED)
def test_version_2_mesh_is_a_sound_solid_containing_version_1(name):
    m1, m2 = part_mesh(name, 1), part_mesh(name, 2)
    assert m2.is_watertight and m2.is_winding_consistent and m2.body_count == 1
    assert m2.volume > m1.volume
    removed = (from_trimesh(m1) - from_trimesh(m2)).volume()
    assert removed < 1e-9  # m^3: < 1 mm^3, the union's 0.1 mm overlap slivers at most
    # inside version 1's bounding box but for the fixing lugs, which reach beyond the outline
    lugs = [_bounds(catalog._feature_solid(f)) for f in s2_lugs(name)]
    lo = np.min([m1.bounds[0]] + [b[0] for b in lugs], axis=0)
    hi = np.max([m1.bounds[1]] + [b[1] for b in lugs], axis=0)
    assert np.allclose(m2.bounds, [lo, hi], atol=1e-9)
    s = part_spec(name, 2)
    assert np.isclose(m2.bounds[0, 2], s.lowest, atol=1e-9)  # still rests on the spigot's end


def test_motor_cap_1_centre_of_mass_stays_on_the_swivel_axis():
    """Motor cap 1 hangs on swivel domes (it turns about the closing axis x): its features balance
    about x, so gravity adds no noticeable torque (< 0.5 mm in y; 0.0014 N m of the domes' 0.05)."""
    c1, c2 = part_mesh("motor_cap_1", 1).center_mass, part_mesh("motor_cap_1", 2).center_mass
    assert abs(c2[1] - c1[1]) < 5e-4


# --- symmetries -------------------------------------------------------------------------------------------

@pytest.mark.parametrize("name", FLANGED)
def test_no_discrete_symmetry_in_version_2(name):
    """At the dataset's tolerance (0.2 mm) neither version has a symmetry (version 1's 1 mm hole
    breaks it); at 1.5 mm version 1's half turn about z appears, version 2 still has none."""
    assert len(discrete_symmetries(part_mesh(name, 2))) == 0
    assert len(discrete_symmetries(part_mesh(name, 2), tol=1.5e-3)) == 0
    assert len(discrete_symmetries(part_mesh(name, 1))) == 0
    S1 = discrete_symmetries(part_mesh(name, 1), tol=1.5e-3)
    assert len(S1) == 1 and np.allclose(S1[0][:3, :3], np.diag([-1.0, -1.0, 1.0]), atol=1e-9)


# --- clearance: fingers, pads, housing, holes, fixtures ------------------------------------------------

def _jaw_pieces(name):
    """Vertices (TCP frame, jaw open) of the left finger's convex solids: body pieces and the pad."""
    body, pad = finger_pieces(name)
    if pad["type"] == "sphere":
        pv = np.asarray(Manifold.sphere(pad["size"][0], 32).translate(pad["pos"]).to_mesh().vert_properties)[:, :3]
    else:
        pv = np.asarray(pad["pos"]) + np.asarray(pad["size"]) * np.array(list(itertools.product([-1, 1], repeat=3)))
    return [p.vertices for p in body], pv


def _swept_hulls(name, approach=0.06):
    """Convex hulls (model frame) the gripper sweeps over the task's grasp sampling range.

    The commanded grasp is ``phi(theta)`` in the model frame, theta within the task's limits
    (the rotation at the 27 corners and mid points of its box, the translation over all of it: a
    translation sweeps a convex solid into the hull of its end positions). Each jaw, relative to
    the part: from ``tx`` outwards of its open position (the far jaw) to closed (pads on the faces,
    the part pushed along the rails), over the approach from ``approach`` above down to the grasp;
    a jaw more than its margin inwards lands on the boss top and slides there (up to the stroke):
    swept with its tip face's highest corner on the boss top (the real finger sits no lower).
    The housing over all of the sampling range.
    """
    s, f = part_spec(name), finger_spec(name)
    lim = np.asarray(load_task(TASK[name]).limits)
    tx = float(np.abs(lim[0]).max())
    rots = list(itertools.product(*[(lim[i, 0], 0.0, lim[i, 1]) for i in (3, 4, 5)]))
    yz = list(itertools.product(lim[1], lim[2]))
    body, pad = _jaw_pieces(name)
    housing = [h.vertices - [0.0, 0.0, tcp_offset(name)] for h in housing_pieces(name)]
    out = []
    for rv in rots:
        R = phi(np.r_[0.0, 0.0, 0.0, rv])[:3, :3]
        for sign in (1.0, -1.0):  # the left jaw and its mirror image
            tip = (body[0] * [sign, 1, 1])[np.abs(body[0][:, 2] + f.tip) < 1e-9] @ R.T
            a_land = s.top - tip[:, 2].max()
            for V in [*body, pad]:
                V = V * [sign, 1.0, 1.0]
                full = [(V + [sign * sh, 0, 0]) @ R.T + [0, ty, tz + a] for sh in (-tx, f.margin)
                        for ty, tz in yz for a in (0.0, approach)]
                land = [(V + [sign * sh, 0, 0]) @ R.T + [0, ty, a] for sh in (f.margin, tx + PGN100.stroke)
                        for ty, _ in yz for a in (a_land, approach)]
                out.append(("jaw", Manifold.hull_points(np.vstack(full))))
                out.append(("landed jaw", Manifold.hull_points(np.vstack(land))))
        for H in housing:
            pts = [H @ R.T + [x, y, z + a] for x, y, z in itertools.product(*lim[:3]) for a in (0.0, approach)]
            out.append(("housing", Manifold.hull_points(np.vstack(pts))))
    return out


#: Minimum clearance (m) of the features to what the gripper sweeps: the jaws at the grasp heights,
#: a jaw landed on the boss top (a failed grasp; sitting no lower than its tip's highest corner on the
#: boss top is conservative), the housing.
CLEARANCE = {"jaw": 0.005, "landed jaw": 0.001, "housing": 0.010}


@pytest.mark.parametrize("name", FLANGED)
def test_features_clear_the_fingers_pads_and_housing(name):
    F = from_trimesh(feature_mesh(name))
    gaps = {}
    for kind, hull in _swept_hulls(name):
        gaps[kind] = min(gaps.get(kind, 1.0), F.min_gap(hull, 0.05))
    for kind, need in CLEARANCE.items():
        assert gaps[kind] >= need, (name, kind, gaps[kind])
    # at the canonical grasp, jaws closed
    f = finger_spec(name)
    body, pad = _jaw_pieces(name)
    closed = [Manifold.hull_points(V * [sign, 1, 1] + [sign * f.margin, 0, 0]) for V in [*body, pad]
              for sign in (1.0, -1.0)]
    assert min(F.min_gap(h, 0.05) for h in closed) >= 0.010


@pytest.mark.parametrize("name", FLANGED)
def test_features_on_the_flange_top_below_the_boss_top_off_the_holes(name):
    s = part_spec(name, 2)
    fm = _mesh_of(_top_features(name))
    assert fm.bounds[0, 2] >= s.flange_top - catalog._SINK - 1e-9  # nothing under the flange's top face
    assert fm.bounds[1, 2] <= s.top - 0.002 + 1e-6  # 2 mm under the boss top (the marker); housing 12 mm above
    F = from_trimesh(fm)
    keep_out = [(s.pin_x, 0.0, s.hole_r + s.hole_chamfer + 0.002), (-s.pin_x, 0.0, s.hole_r + 0.001 + 0.002)]
    keep_out += [(x, y, r + 0.0025) for x, y, r in s.bolt_holes]  # room for the bolt heads
    for x, y, r in keep_out:
        column = Manifold.cylinder(0.2, r, r, 64).translate((x, y, -0.1))
        assert (F ^ column).volume() == 0.0, (name, x, y)
    # inside the flange's outline (nothing overhangs the rails or the block)
    if s.flange == "disc":
        assert np.hypot(fm.vertices[:, 0], fm.vertices[:, 1]).max() <= 0.5 * s.flange_size[0] - 0.002 + 1e-9
    else:
        assert (np.abs(fm.vertices[:, :2]).max(0) <= 0.5 * np.asarray(s.flange_size) - 0.002 + 1e-9).all()


@pytest.mark.parametrize("name", FLANGED)
def test_features_keep_away_from_the_fixtures(name):
    """The block (installed part) and the start stand (part on its rails, slid +-10 mm) are below the
    flange, the features above it: at least the flange's thickness apart."""
    s = part_spec(name, 2)
    F = _top_features(name)
    T_target_model = installed_offset(name)
    for pieces, slides in ((motor_block(name), (0.0,)), (start_stand(name), (-0.01, 0.0, 0.01))):
        for p in pieces:
            for dx in slides:  # fixture vertices in the model frame
                v = p.vertices - T_target_model[:3, 3] - [dx, 0.0, 0.0]
                assert F.min_gap(Manifold.hull_points(v), 0.05) >= s.flange_t - catalog._SINK - 1e-6


@pytest.mark.parametrize("name", FLANGED)
def test_fixing_lugs_in_the_flange_plane_beyond_the_outline_clear_of_holes_and_rails(name):
    """The lugs are flush with the flange's top face, their underside above its seating face (off
    the block: no contact of the installation changes up to a tilt beyond Table 1's limits), reach
    at least 5 mm beyond its outline (a feature seen from below), keep 2 mm off the holes and the
    block's pin and bore, and 1 mm off the start stand's rails with the part slid +-10 mm."""
    s = part_spec(name, 2)
    lugs = s2_lugs(name)
    assert lugs
    z0, z1 = s.bottom - 0.01, s.flange_top + 0.01  # the flange's outline as a prism
    if s.flange == "disc":
        outline = Manifold.cylinder(z1 - z0, 0.5 * s.flange_size[0], 0.5 * s.flange_size[0], 256).translate((0, 0, z0))
    else:
        outline = catalog._rounded_rect(*s.flange_size, s.corner_r, z0, z1)
    T_target_model = installed_offset(name)
    for lug in lugs:
        L = catalog._feature_solid(lug)
        lo, hi = _bounds(L)
        assert np.isclose(hi[2], s.flange_top, atol=1e-9) and lo[2] >= s.bottom + 0.002
        beyond = L - outline
        assert beyond.volume() > 0.0
        ext = np.ptp(_bounds(beyond), axis=0)
        assert ext[:2].min() >= 0.005 - 1e-9, (name, lug.name, ext)
        # tilted by the task's largest tilt (Table 1's rx and ry at once), in any direction, the
        # flange's lowest edge stays lower than the lug's underside: the flange meets the block first
        tilt = np.hypot(*np.abs(np.asarray(load_task(TASK[name]).limits)[3:5]).max(axis=1))
        u = np.column_stack([np.cos(a := np.linspace(0.0, 2 * np.pi, 721)), np.sin(a)])
        lug_xy = np.array([[x, y] for x in (lo[0], hi[0]) for y in (lo[1], hi[1])])
        outline_xy = np.asarray(outline.to_mesh().vert_properties)[:, :2]
        beyond_edge = (lug_xy @ u.T).max(0) - (outline_xy @ u.T).max(0)
        assert beyond_edge.max() * np.sin(tilt) < lo[2] - s.bottom, (name, lug.name, beyond_edge.max(), tilt)
        for x, y, r in [(s.pin_x, 0.0, s.hole_r + s.hole_chamfer), (-s.pin_x, 0.0, s.hole_r + 0.001),
                        *s.bolt_holes]:
            column = Manifold.cylinder(0.2, r + 0.002, r + 0.002, 64).translate((x, y, -0.1))
            assert (L ^ column).volume() == 0.0, (name, lug.name, x, y)
        for pieces, slides, need in ((motor_block(name), (0.0,), None), (start_stand(name), (-0.01, 0.0, 0.01), 0.001)):
            for p in pieces:
                for dx in slides:
                    v = p.vertices - T_target_model[:3, 3] - [dx, 0.0, 0.0]
                    gap = L.min_gap(Manifold.hull_points(v), 0.05)
                    if need is not None:
                        assert gap >= need, (name, lug.name, p.role, dx, gap)
                    elif p.role in ("pin", "bore"):
                        assert gap >= 0.002, (name, lug.name, p.role, gap)


# --- seen in depth, told apart by the verification ---------------------------------------------------------

def _view(az_deg, el_deg, distance=0.55, target=(0.0, 0.0, 0.01)):
    az, el = np.radians(az_deg), np.radians(el_deg)
    eye = np.asarray(target) + distance * np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    return look_at(eye, target)


def _render(mesh, T_world_model, T_world_sensor, camera):
    import trimesh

    table = trimesh.creation.box((1.0, 1.0, 0.03))
    table.apply_translation((0.0, 0.0, -0.015))
    r = Renderer([SceneObject(mesh, T_world_model, np.array([120, 120, 120]), 1, "part"),
                  SceneObject(table, np.eye(4), np.array([180, 180, 180]), 0, "table")])
    return r.render(camera, T_world_sensor, color=False)


def _turns(name):
    z = lambda deg: rotation_about([0, 0, 1], np.radians(deg), np.zeros(3))  # noqa: E731
    out = {"half turn about z": z(180.0), "half turn about x": rotation_about([1, 0, 0], np.pi, np.zeros(3))}
    if name == "motor_cap_2":  # the round cap: turns about its axis too
        out.update({"30 deg about z": z(30.0), "60 deg about z": z(60.0)})
    return out


def _scene(name, version, view, camera, voxel):
    """Model keypoints and normals, the true pose, the scene's keypoints (tree) and normals, the depth."""
    import open3d as o3d
    from scipy.spatial import cKDTree

    mesh = part_mesh(name, version)
    T = np.eye(4)
    T[2, 3] = -part_spec(name).lowest  # upright on the table, resting on its spigot
    T_ws = _view(*view)
    out = _render(mesh, T, T_ws, camera)
    depth = apply_noise(out.depth, out.cos_incidence, camera, np.random.default_rng(0))
    depth = np.where((out.label == 0) & (depth > 0), depth, 0.0)  # the part (the table removed)
    p, _ = depth_to_points(depth, camera.K)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(p @ T_ws[:3, :3].T + T_ws[:3, 3])).voxel_down_sample(voxel)
    pc.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel, max_nn=30))
    model = sample_mesh_cloud(mesh.vertices, mesh.faces, spacing=voxel, seed=0)
    return mesh, T, T_ws, out.depth, model, cKDTree(np.asarray(pc.points)), np.asarray(pc.normals)


@pytest.mark.parametrize("name", FLANGED)
def test_version_2_features_visible_in_depth(name):
    camera = D415_848x480()
    for view in VIEWS:
        for version in (1, 2):
            mesh, T, T_ws, depth, *_ = _scene(name, version, view, camera, 2e-3)
            for label, F in _turns(name).items():
                changed = int((np.abs(_render(mesh, T @ F, T_ws, camera).depth - depth) > 3e-3).sum())
                if version == 2 or "x" in label:  # upside down differs on either version
                    assert changed >= N_PIXELS, (name, version, view, label, changed)
                elif label == "half turn about z":
                    assert changed < N_PIXELS / 3, (name, version, view, label, changed)


@pytest.mark.parametrize("name", FLANGED)
def test_upside_down_half_turn_visible_in_depth(name):
    """A part lying upside down (on its boss top) shows its flange's underside: the fixing lugs make
    its half turn about the part's axis differ over at least ``N_PIXELS`` pixels, where without them
    (the features on the flange's top face hidden under it) the underside is nearly symmetric."""
    camera = D415_848x480()
    s = part_spec(name, 2)
    down = rotation_about([1, 0, 0], np.pi, np.zeros(3))
    down[2, 3] = s.top  # resting on the boss top
    F = rotation_about([0, 0, 1], np.pi, np.zeros(3))
    without = replace(s, features=tuple(f for f in s.features if not f.in_flange))
    solid = catalog._flanged_solid(without)
    for f in without.features:
        solid = solid + catalog._feature_solid(f)
    for view in VIEWS:
        T_ws = _view(*view)
        changed = {}
        for label, mesh in (("with lugs", part_mesh(name, 2)), ("without", _mesh_of(solid))):
            depth = _render(mesh, down, T_ws, camera).depth
            changed[label] = int((np.abs(_render(mesh, down @ F, T_ws, camera).depth - depth) > 3e-3).sum())
        assert changed["with lugs"] >= N_PIXELS, (name, view, changed)
        assert changed["with lugs"] > 1.5 * changed["without"], (name, view, changed)


#: The shared verification's support (explained model keypoints, ``estimators.verify.support``) at the
#: sensor's resolution (2 mm keypoints, distance 2 mm, |cos| >= 0.8): the half turn about z must lose
#: more than the verification's 5 % margin on version 2 (measured: 0.83-0.944 of the true pose's support
#: over the views; motor cap 1's 0.944 since its anti-rotation hole lost its 0.5 mm chamfer, 0.93
#: before), while on version 1 it ties within the sampling noise (0.98-1.03).
MAX_FLIP_RATIO_V2 = 0.95
MIN_FLIP_RATIO_V1 = 0.95


@pytest.mark.parametrize("name", FLANGED)
def test_verification_tells_the_half_turn_apart_on_version_2_only(name):
    camera = D415_848x480()
    voxel = 2e-3
    F = rotation_about([0, 0, 1], np.pi, np.zeros(3))
    for view in VIEWS:
        ratio = {}
        for version in (1, 2):
            _, T, _, _, model, tree, normals = _scene(name, version, view, camera, voxel)
            true = support(T, model.points, model.normals, tree, normals, voxel, 0.8)[0]
            flip = support(T @ F, model.points, model.normals, tree, normals, voxel, 0.8)[0]
            ratio[version] = flip / true
        assert ratio[2] <= MAX_FLIP_RATIO_V2, (name, view, ratio)
        assert ratio[1] >= MIN_FLIP_RATIO_V1, (name, view, ratio)
