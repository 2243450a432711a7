"""The indoor, tabletop, dishwasher and door worlds of make3d.sim (issue 3)."""

import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("pybullet")

from make3d.core.camera import CameraIntrinsics  # noqa: E402
from make3d.errors import InvalidInputError  # noqa: E402
from make3d.sim import make_world  # noqa: E402
from make3d.sim.camera import import_pybullet  # noqa: E402
from make3d.sim.shapes import (convex_hull_2d, lathe, quaternion, rods, rotation,  # noqa: E402
                               slab, tube)
from make3d.sim.world import SimWorld, View, keypoint_visibility  # noqa: E402

WORLDS = ["indoor", "tabletop", "dishwasher", "door"]


@pytest.fixture(scope="module")
def tiny():
    """One 64 x 48 world of each kind, shared by the cheap tests."""
    worlds = {name: make_world(name, width=64, height=48) for name in WORLDS}
    yield worlds
    for w in worlds.values():
        w.close()


def _bytes(view):
    return view.rgb.tobytes(), view.depth.tobytes(), view.seg.tobytes()


# ---------------------------------------------------------------------- every world

@pytest.mark.parametrize("name", WORLDS)
def test_same_seed_same_pixels(tiny, name):
    w = tiny[name]
    a, _ = w.reset(seed=11)
    w.reset(seed=12)
    b, _ = w.reset(seed=11)
    assert _bytes(a) == _bytes(b)
    assert json.dumps(a.labels, sort_keys=True) == json.dumps(b.labels, sort_keys=True)
    with make_world(name, width=64, height=48) as fresh:  # another client, same pixels
        c, _ = fresh.reset(seed=11)
    assert _bytes(a) == _bytes(c)


@pytest.mark.parametrize("name", WORLDS)
def test_different_seeds_differ(tiny, name):
    w = tiny[name]
    a, _ = w.reset(seed=1)
    b, _ = w.reset(seed=2)
    assert a.rgb.tobytes() != b.rgb.tobytes()
    assert a.depth.tobytes() != b.depth.tobytes()


@pytest.mark.parametrize("name", WORLDS)
def test_depth_finite_exactly_where_something_was_hit(tiny, name):
    w = tiny[name]
    for seed in (3, 4):
        view, info = w.reset(seed=seed)
        hit = view.seg >= 0
        assert hit.mean() > 0.5
        assert np.isfinite(view.depth[hit]).all() and (view.depth[hit] > 0).all()
        assert np.isnan(view.depth[~hit]).all()
        assert view.rgb.shape == (48, 64, 3) and view.rgb.dtype == np.uint8
        assert info["world"] == name and info["n_bodies"] > 3


@pytest.mark.parametrize("name", WORLDS)
def test_labels_are_json_and_name_real_bodies(tiny, name):
    w = tiny[name]
    for seed in (5, 6):
        view, info = w.reset(seed=seed)
        text = json.dumps(view.labels, allow_nan=False)
        assert json.dumps(info["labels"], allow_nan=False) == text
        ids = {b for ids in view.labels["classes"].values() for b in ids}
        n = import_pybullet().getNumBodies(physicsClientId=w.client)
        assert ids and all(0 <= b < n for b in ids)
        assert set(np.unique(view.seg[view.seg >= 0]).tolist()) <= ids


@pytest.mark.parametrize("name", WORLDS)
def test_close_is_idempotent(name):
    w = make_world(name, width=32, height=24)
    w.reset(seed=0)
    w.close()
    w.close()
    with pytest.raises(InvalidInputError, match="closed"):
        w.reset(seed=0)


@pytest.mark.parametrize("name", WORLDS)
def test_detail_levels_build(name):
    with make_world(name, width=32, height=24, detail=1) as w:
        view, info = w.reset(seed=7)
        assert info["detail"] == 1 and (view.seg >= 0).any()


# ---------------------------------------------------------------------- geometry helpers

def _winding_agrees(mesh):
    v = mesh.vertices[mesh.indices]
    fn = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    big = np.linalg.norm(fn, axis=1) > 1e-12
    return (np.sum(fn[big] * mesh.normals[mesh.indices[big, 0]], 1) > 0).all()


def _volume(mesh):
    v = mesh.vertices[mesh.indices]
    return float(np.sum(np.einsum("ij,ij->i", v[:, 0], np.cross(v[:, 1], v[:, 2]))) / 6.0)


def test_lathe_cup_is_closed_with_the_right_volume():
    r, t, h = 0.04, 0.005, 0.1
    cup = lathe([0, r, r, r - t, r - t, 0], [0, 0, h, h, t, t], 256)
    expected = math.pi * (r * r * h - (r - t) ** 2 * (h - t))
    assert _volume(cup) == pytest.approx(expected, rel=2e-3)
    assert _winding_agrees(cup)


@pytest.mark.parametrize("make", [
    lambda: tube([[0, 0, 0], [0.05, 0, 0.02], [0.08, 0, 0.08], [0.05, 0, 0.12]], 0.006, 8),
    lambda: rods([[0, 0, 0], [0, 0.2, 0], [0.1, 0.1, 0]], [[0.5, 0, 0], [0, 0.2, 0.3],
                                                           [0.1, 0.1, -0.2]], 0.003, 6),
    lambda: slab((1.3, 0.06, 1.1), tile=0.5, centre=(1, 2, 3)),
])
def test_meshes_face_outwards(make):
    assert _winding_agrees(make())


def test_slab_cells_and_continuous_uvs():
    m = slab((2.0, 0.05, 1.0), tile=1.0, cell=0.5)
    edges = np.linalg.norm(np.diff(m.vertices[m.indices], axis=1), axis=2)
    assert edges.max() <= 0.5 * math.sqrt(2) + 1e-9
    # two boxes side by side: a front vertex on their shared edge has one UV
    a = slab((0.5, 0.05, 1.0), centre=(-0.5, 0, 1))
    b = slab((0.5, 0.05, 1.0), centre=(0.5, 0, 1))
    pa = (np.abs(a.vertices[:, 0]) < 1e-9) & (a.normals[:, 1] < -0.5)
    pb = (np.abs(b.vertices[:, 0]) < 1e-9) & (b.normals[:, 1] < -0.5)
    ua = a.uvs[pa][np.lexsort(a.vertices[pa].T)]
    ub = b.uvs[pb][np.lexsort(b.vertices[pb].T)]
    assert np.allclose(ua, ub)


def test_quaternion_matches_pybullet():
    p = import_pybullet()
    R = rotation("z", 0.7) @ rotation("x", 2.9) @ rotation([1, 2, 3], -1.1)
    back = np.array(p.getMatrixFromQuaternion(quaternion(R))).reshape(3, 3)
    assert np.allclose(back, R, atol=1e-9)
    assert np.allclose(np.array(p.getMatrixFromQuaternion(quaternion(rotation("x", math.pi))))
                       .reshape(3, 3), rotation("x", math.pi), atol=1e-9)


def test_convex_hull_2d():
    rng = np.random.default_rng(2376609660)
    pts = rng.uniform(-1, 1, (200, 2))
    square = np.array([[-2.0, -2], [2, -2], [2, 2], [-2, 2]])
    hull = convex_hull_2d(np.vstack([pts, square]))
    assert sorted(map(tuple, hull.tolist())) == sorted(map(tuple, square.tolist()))


def test_keypoint_visibility_known_answer():
    K = CameraIntrinsics.from_fov(40, 30, 60.0)
    depth = np.full((30, 40), 2.0, np.float32)
    depth[:, :5] = np.nan
    view = View(np.zeros((30, 40, 3), np.uint8), depth, np.zeros((30, 40), np.int32), K, np.eye(4))
    world = SimpleNamespace(near=0.05, project=lambda P, v: SimWorld.project(None, P, v))
    pts = [[0.0, 0.0, 2.0],      # on the seen surface
           [0.0, 0.0, 2.5],      # behind it: occluded
           [0.0, 0.0, 1.9],      # floating 10 cm in front of it: not what is seen
           [0.0, 0.0, 2.004],    # on a thin part's axis, 4 mm behind its front
           [5.0, 0.0, 2.0],      # outside the image
           [-1.3, 0.0, 2.0],     # over the NaN columns
           [0.0, 0.0, -2.0]]     # behind the camera
    uv, z, vis = keypoint_visibility(world, view, pts, slack=[0, 0, 0, 0.005, 0, 0, 0])
    assert vis.tolist() == [True, False, False, True, False, False, False]
    assert uv[0] == pytest.approx([K.cx, K.cy])
    assert np.isnan(uv[-1]).all() and z[-1] == -2.0


# ---------------------------------------------------------------------- tabletop / dishwasher

def _grasp_points(view):
    for o in view.labels["objects"]:
        for uv, ok, part in zip(o["grasp_points_2d"], o["points_visible"], o["grasp_parts"]):
            yield o, uv, ok, part


def _lands_on(seg, uv, body):
    c, r = int(round(uv[0])), int(round(uv[1]))
    return (seg[max(r - 1, 0):r + 2, max(c - 1, 0):c + 2] == body).any()


@pytest.mark.parametrize("name", ["tabletop", "dishwasher"])
def test_visible_grasp_points_land_on_their_object(name):
    seen = 0
    with make_world(name, width=160, height=120) as w:
        for seed in range(4):
            view, _ = w.reset(seed=seed)
            for o, uv, ok, part in _grasp_points(view):
                if ok:
                    seen += 1
                    assert _lands_on(view.seg, uv, o["body"]), (seed, o["class"], part)
            for o in view.labels["objects"]:
                assert o["visible"] == any(o["points_visible"])
                assert o["pixels"] == int((view.seg == o["body"]).sum())
                for region in o["grasp_regions"]:
                    assert region["polygon_2d"] is None or len(region["polygon_2d"]) >= 3
    assert seen >= 10


def test_tabletop_objects_rest_apart_and_surface_points_are_seen_by_rays():
    p = import_pybullet()
    with make_world("tabletop", width=160, height=120, collision=True) as w:
        checked = 0
        for seed in range(3):
            view, _ = w.reset(seed=seed, options={"classes": ["book", "eraser", "mug"],
                                                   "n_objects": 6})
            objs = view.labels["objects"]
            assert len(objs) >= 2
            table = view.labels["classes"]["table"][0]
            for i, a in enumerate(objs):
                assert a["world_from_object"][2][3] == pytest.approx(view.labels["support_z"])
                for b in objs[i + 1:]:  # not touching each other
                    assert not p.getClosestPoints(a["body"], b["body"], 0.0,
                                                  physicsClientId=w.client)
                gaps = [c[8] for c in p.getClosestPoints(a["body"], table, 0.002,
                                                         physicsClientId=w.client)]
                # resting on the table (contact within the 2 mm collision margin), not sunk
                assert gaps and min(gaps) > -0.0035
            eye = view.world_from_camera[:3, 3]
            for o, uv, ok, part in _grasp_points(view):
                if ok and part in ("spine", "top"):  # points on the surface
                    g = np.array(o["grasp_points_3d"][o["grasp_parts"].index(part)])
                    hit = p.rayTest(eye.tolist(), (eye + 1.02 * (g - eye)).tolist(),
                                    physicsClientId=w.client)[0]
                    assert hit[0] == o["body"]
                    checked += 1
        assert checked >= 2


def test_dishwasher_plates_stand_and_cups_are_upside_down():
    with make_world("dishwasher", width=64, height=48) as w:
        for seed in range(3):
            view, _ = w.reset(seed=seed)
            kinds = {o["class"] for o in view.labels["objects"]}
            assert "plate" in kinds
            for o in view.labels["objects"]:
                up = np.array(o["world_from_object"])[:3, 2]  # the object's own z axis
                if o["class"] == "plate":
                    assert abs(up[2]) < 0.2  # upright: its axis is horizontal
                    top = max(q[2] for q in o["grasp_points_3d"])
                    assert top > view.labels["support_z"] + 0.18  # the top edge is graspable
                else:
                    assert up[2] < -0.99
            rack = view.labels["rack"]
            assert rack["body"] in view.labels["classes"]["rack"]
            assert rack["pull_direction"] == [-1.0, 0.0, 0.0]


def test_unknown_object_class_is_refused():
    with make_world("tabletop", width=32, height=24) as w:
        with pytest.raises(InvalidInputError, match="classes"):
            w.reset(seed=0, options={"classes": ["spoon"]})


# ---------------------------------------------------------------------- door / elevator

@pytest.mark.parametrize("handle", ["lever-left", "lever-right", "knob"])
def test_door_handle_keypoints_and_joints(handle):
    p = import_pybullet()
    with make_world("door", width=160, height=120, collision=True) as w:
        seen = 0
        for seed in range(3):
            view, _ = w.reset(seed=seed, options={"kind": "door", "handle": handle,
                                                  "double": False, "ajar": False})
            (h,) = view.labels["handles"]
            assert h["type"] == handle and h["door_angle"] == 0.0
            assert h["axis"] == pytest.approx([0.0, -1.0, 0.0], abs=1e-6)
            eye = view.world_from_camera[:3, 3]
            if h["handle_visible"]:
                seen += 1
                assert _lands_on(view.seg, h["handle_2d"], h["body"])
                g = np.array(h["handle_3d"])
                hit = p.rayTest(eye.tolist(), (eye + 1.05 * (g - eye)).tolist(),
                                physicsClientId=w.client)[0]
                assert hit[0] == h["body"] and hit[1] == h["handle_joint"]  # the handle's link
            if handle != "knob":
                # seed §6.6: a right-turn lever has its axis at its left end
                right = h["end_3d"][0] > h["axis_3d"][0]
                assert right == (handle == "lever-right")
                # turning by turn_sign * turn_angle pushes the lever's free end down
                p.resetJointState(h["body"], 1, h["turn_sign"] * h["turn_angle"],
                                  physicsClientId=w.client)
                assert h["handle_limits"][0] <= h["turn_sign"] * h["turn_angle"] <= h["handle_limits"][1]
                turned = w.handle_keypoints(0)
                assert turned["end_3d"][2] < h["end_3d"][2] - 0.5 * h["length"]
                assert turned["axis_3d"] == pytest.approx(h["axis_3d"], abs=1e-6)
            # opening the door: the handle moves away (push) or towards the camera (pull)
            p.resetJointState(h["body"], 0, h["door_open_sign"] * 0.6, physicsClientId=w.client)
            moved = np.array(w.handle_keypoints(0)["handle_3d"]) - np.array(h["handle_3d"])
            assert (moved[1] > 0.1) == (h["opens"] == "push")
            assert w.render().labels["handles"][0]["door_angle"] == pytest.approx(
                h["door_open_sign"] * 0.6)
        assert seen >= 2


def test_double_door_has_two_aligned_handles():
    with make_world("door", width=64, height=48) as w:
        view, _ = w.reset(seed=1, options={"kind": "door", "double": True, "handle": "lever-left"})
        a, b = view.labels["handles"]
        assert {a["hinge_side"], b["hinge_side"]} == {"left", "right"}
        assert a["handle_3d"][2] == pytest.approx(b["handle_3d"][2])  # horizontally aligned
        assert abs(a["handle_3d"][0] - b["handle_3d"][0]) < 0.5       # in close proximity


@pytest.mark.parametrize("panel", ["call", "floors"])
def test_elevator_buttons(panel):
    p = import_pybullet()
    with make_world("door", width=320, height=240, collision=True) as w:  # buttons are small
        checked = 0
        for seed in range(4):
            view, _ = w.reset(seed=seed, options={"kind": "elevator", "panel": panel})
            labels = view.labels
            assert labels["kind"] == "elevator" and labels["panel"]["type"] == panel
            buttons = labels["buttons"]
            names = [b["label"] for b in buttons]
            if panel == "call":
                assert 1 <= len(buttons) <= 2 and set(names) <= {"up", "down"}
                if len(buttons) == 2:  # "up" above "down", vertically aligned
                    up, down = (buttons if names[0] == "up" else buttons[::-1])
                    assert up["centre_3d"][2] > down["centre_3d"][2]
                    assert up["centre_3d"][0] == pytest.approx(down["centre_3d"][0])
            else:
                assert names[0] == "1" and len(buttons) >= 4
            eye = view.world_from_camera[:3, 3]
            for b in buttons:
                assert b["normal"] == [0.0, -1.0, 0.0]
                if b["visible"] and b["radius_px"] >= 1.5:
                    assert _lands_on(view.seg, b["centre_2d"], b["body"])
                    c = np.array(b["centre_3d"])
                    hit = p.rayTest(eye.tolist(), (eye + 1.02 * (c - eye)).tolist(),
                                    physicsClientId=w.client)[0]
                    assert hit[0] == b["body"]
                    checked += 1
        assert checked >= 2


def test_door_world_refuses_unknown_options():
    with make_world("door", width=32, height=24) as w:
        with pytest.raises(InvalidInputError, match="kind"):
            w.reset(seed=0, options={"kind": "window"})
        with pytest.raises(InvalidInputError, match="handle"):
            w.reset(seed=0, options={"kind": "door", "handle": "pull-bar"})
        w.reset(seed=0, options={"kind": "elevator"})
        with pytest.raises(InvalidInputError, match="handle index"):
            w.handle_keypoints(0)


# ---------------------------------------------------------------------- indoor

def test_indoor_camera_at_eye_height_facing_a_wall_2_to_12_m_away():
    p = import_pybullet()
    with make_world("indoor", width=64, height=48, collision=True) as w:
        on_wall = 0
        for seed in range(6):
            view, _ = w.reset(seed=seed)
            labels = view.labels
            T = view.world_from_camera
            eye = T[:3, 3]
            x0, y0, x1, y1 = labels["rooms"][labels["camera_room"]]["rect"]
            assert x0 < eye[0] < x1 and y0 < eye[1] < y1
            assert 1.3 <= eye[2] <= 1.8
            assert abs(T[2, 2]) < math.sin(math.radians(13))  # level or slightly tilted
            assert 2.0 <= labels["wall_distance"] <= 12.0
            fwd = T[:3, 2].copy()
            fwd[2] = 0
            fwd /= np.linalg.norm(fwd)
            hit = p.rayTest(eye.tolist(), (eye + 20 * fwd).tolist(), physicsClientId=w.client)[0]
            assert hit[0] >= 0
            d = hit[2] * 20
            if not any(door["state"] == "open" for door in labels["doors"]):
                assert d <= labels["wall_distance"] + 0.2  # nothing beyond the room's wall...
            if hit[0] in labels["classes"]["wall"]:  # ...and the wall where the label says
                assert d == pytest.approx(labels["wall_distance"], abs=0.01)
                on_wall += 1
            for door in labels["doors"]:
                assert door["state"] in ("open", "closed")
                assert door["body"] is None or door["body"] in labels["classes"]["door"]
        assert on_wall >= 1


def test_bad_render_arguments_are_one_clear_error():
    from make3d.errors import InvalidInputError
    from make3d.sim import make_world

    with make_world("outdoor", width=64, height=48) as world:
        world.reset(seed=0)
        for call, match in ((lambda: world.render_stereo("0.1"), "stereo baseline"),
                            (lambda: world.render(None, (1, 2, 3)), "CameraIntrinsics"),
                            (lambda: world.render(np.full((4, 4), np.nan)), "finite"),
                            (lambda: world.render(np.eye(3)), r"\(4, 4\) pose")):
            with pytest.raises(InvalidInputError, match=match):
                call()
