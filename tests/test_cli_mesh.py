"""`make3d mesh` end to end, its bad inputs, the off-screen views, and the mesh benchmarks."""

import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from make3d.cli.main import cli
from make3d.core.camera import CameraIntrinsics
from make3d.core.mesh import mesh_from_planes, project_uv
from make3d.io.depthmaps import write_planes
from make3d.io.images import write_image
from make3d.io.meshes import read_mesh

ROOT = Path(__file__).resolve().parent.parent


def _planes(folder, name="scene", *, labels=None, alpha=None, photo=True, size=(96, 64)):
    """NAME.planes.npz of two planes (2 m and 4 m) and, beside it, NAME.png."""
    W, H = size
    k = CameraIntrinsics.from_fov(W, H, 60.0)
    if labels is None:
        labels = np.zeros((H, W), np.int32)
        labels[:, W // 2:] = 1
    if alpha is None:
        alpha = np.array([[0.0, 0.05, 0.5], [0.0, 0.0, 0.25]])
    path = Path(folder) / f"{name}.planes.npz"
    mrf = {"edges": np.array([[0, 1]]), "y": np.array([0.2])} if len(alpha) > 1 else {}
    write_planes(path, labels=labels, alpha=alpha, intrinsics=k, image_shape=(2 * H, 2 * W),
                 extra=mrf)
    if photo:
        rng = np.random.default_rng(1)
        write_image(Path(folder) / f"{name}.png", rng.random((2 * H, 2 * W, 3)))
    return path


def _json_lines(result):
    return [json.loads(line) for line in result.stdout.splitlines() if line.strip()]


def test_mesh_from_a_planes_file(runner, tmp_path):
    src = _planes(tmp_path)
    out = tmp_path / "model.glb"
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    (line,) = _json_lines(r)
    assert line["outputs"]["model"] == [str(out)]
    assert line["texture"].endswith("scene.png") and line["open_nodes"] > 0
    back = read_mesh(out)
    assert len(back.vertices) == line["vertices"] and len(back.faces) == line["faces"]
    assert back.visual.material.baseColorTexture.size == (192, 128)
    assert "faces" in r.stderr and str(out) in r.stderr


def test_batch_into_a_folder_goes_on_after_a_bad_input(runner, tmp_path):
    d = tmp_path / "d"
    d.mkdir()
    good = [_planes(d, "a"), _planes(d, "b")]
    bad = d / "old.planes.npz"
    np.savez(bad, labels=np.zeros((4, 4), np.int32), alpha=np.zeros((1, 3)),
             meta=np.array(json.dumps({"format": "make3d-planes", "version": 0})))
    out = tmp_path / "models"
    r = runner.invoke(cli, ["mesh", str(good[0]), str(bad), str(good[1]), "--out", str(out),
                            "--format", "obj", "--json"])
    assert r.exit_code == 1
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("make3d: error")]
    assert len(errors) == 1 and "version 0" in errors[0] and "Traceback" not in r.output
    assert sorted(os.listdir(out)) == ["a.mtl", "a.obj", "a_obj_texture.jpg",
                                       "b.mtl", "b.obj", "b_obj_texture.jpg"]
    assert [("error" in x) for x in _json_lines(r)] == [False, True, False]


@pytest.mark.parametrize("fmt", ["gltf", "ply", "wrl"])
def test_formats_beside_the_input(runner, tmp_path, fmt):
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(src), "--format", fmt])
    assert r.exit_code == 0, r.output
    back = read_mesh(tmp_path / f"scene.{fmt}")
    assert len(back.faces) > 0


def test_point_cloud_and_max_faces(runner, tmp_path):
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "pc.ply"),
                            "--point-cloud", "--json"])
    assert r.exit_code == 0, r.output
    assert len(read_mesh(tmp_path / "pc.ply").vertices) == _json_lines(r)[0]["points"] == 96 * 64
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "small.glb"),
                            "--max-faces", "300", "--json"])
    assert r.exit_code == 0, r.output
    assert 0 < _json_lines(r)[0]["faces"] <= 300
    assert len(read_mesh(tmp_path / "small.glb").faces) <= 300


def test_sky_drop_and_backdrop(runner, tmp_path):
    lab = np.zeros((64, 96), np.int32)
    lab[:20] = -1
    src = _planes(tmp_path, labels=lab, alpha=np.array([[0.0, 0.0, 0.5]]))
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "drop.glb"), "--sky",
                            "drop", "--json"])
    assert r.exit_code == 0 and _json_lines(r)[0]["backdrop_faces"] == 0
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "back.glb"), "--json"])
    assert r.exit_code == 0 and _json_lines(r)[0]["backdrop_faces"] > 0


def test_occlusions_from_the_gap_or_from_the_planes_file(runner, tmp_path):
    src = _planes(tmp_path)                     # 2 m beside 4 m: an occlusion
    args = ["mesh", str(src), "--out", str(tmp_path / "m.glb"), "--json", "--overwrite"]
    assert _json_lines(runner.invoke(cli, args))[0]["open_nodes"] > 0
    # the file's y (0.2) still calls it an occlusion; with that test off too all is joined
    assert _json_lines(runner.invoke(cli, args + ["--occlusion-gap", "inf"]))[0][
        "y_open_nodes"] > 0
    joined = _json_lines(runner.invoke(cli, args + ["--occlusion-gap", "inf",
                                                    "--occlusion-y", "0"]))[0]
    assert joined["open_nodes"] == 0
    # the same plane on both sides, but the file marks their boundary as an occlusion
    same = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 0.5]])
    lab = np.zeros((64, 96), np.int32)
    lab[:, 48:] = 1
    k = CameraIntrinsics.from_fov(96, 64, 60.0)
    for flag, opened in ((False, False), (True, True)):
        write_planes(src, labels=lab, alpha=same, intrinsics=k, image_shape=(128, 192),
                     extra={"edges": np.array([[0, 1]]), "occluded": np.array([flag])})
        line = _json_lines(runner.invoke(cli, args))[0]
        assert (line["open_nodes"] > 0) == opened


def test_existing_outputs_are_kept_unless_overwrite(runner, tmp_path):
    src = _planes(tmp_path)
    out = tmp_path / "m.glb"
    assert runner.invoke(cli, ["mesh", str(src), "--out", str(out)]).exit_code == 0
    stamp = out.stat().st_mtime_ns
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out)])
    assert r.exit_code == 0 and "skipped" in r.stderr and out.stat().st_mtime_ns == stamp
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out), "--overwrite"])
    assert r.exit_code == 0 and out.stat().st_mtime_ns != stamp


def test_paths_from_stdin(runner, tmp_path):
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", "-", "--out", str(tmp_path / "o")], input=f"{src}\n")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "o" / "scene.glb").is_file()


def _one_error_line(r):
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("make3d: error: "), r.output
    assert "Traceback" not in r.output and r.stdout == ""
    return lines[0]


def test_planes_file_of_another_version(runner, tmp_path):
    src = tmp_path / "new.planes.npz"
    np.savez(src, labels=np.zeros((4, 4), np.int32), alpha=np.zeros((1, 3)),
             meta=np.array(json.dumps({"format": "make3d-planes", "version": 99})))
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "o.glb")])
    assert r.exit_code == 1
    assert "version 99" in _one_error_line(r) and "upgrade make3d" in r.stderr
    assert not (tmp_path / "o.glb").exists()


def test_no_valid_depth(runner, tmp_path):
    behind = _planes(tmp_path, "behind", alpha=np.array([[0, 0, -0.5], [0, 0, -1.0]]))
    r = runner.invoke(cli, ["mesh", str(behind), "--out", str(tmp_path / "o.glb")])
    assert r.exit_code == 1 and "no valid depth" in _one_error_line(r)
    sky = _planes(tmp_path, "sky", labels=np.full((64, 96), -1, np.int32))
    r = runner.invoke(cli, ["mesh", str(sky), "--out", str(tmp_path / "o.glb"),
                            "--point-cloud"])
    assert r.exit_code == 1 and "no valid depth" in _one_error_line(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "behind.planes.npz", "behind.png", "sky.planes.npz", "sky.png"]


def test_unknown_extension(runner, tmp_path):
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "scene.stl")])
    assert r.exit_code == 2 and "unknown mesh format '.stl'" in _one_error_line(r)
    r = runner.invoke(cli, ["mesh", str(src), "--preview", str(tmp_path / "v.jpg")])
    assert r.exit_code == 2 and "PNG" in _one_error_line(r)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.planes.npz", "scene.png"]


def test_a_trailing_slash_names_a_folder(runner, tmp_path):
    """`--out models.v1/` is a folder (to be made), not a file of format '.v1'."""
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "models.v1") + "/",
                            "--preview", str(tmp_path / "views.v1") + "/"])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "models.v1" / "scene.glb").is_file()
    assert len(list((tmp_path / "views.v1").glob("scene*.png"))) == 1


def test_a_folder_as_input_asks_for_a_photo_or_planes_file(runner, tmp_path):
    (tmp_path / "shots").mkdir()
    r = runner.invoke(cli, ["mesh", str(tmp_path / "shots"), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and "is a folder" in _one_error_line(r)
    assert "planes.npz" in _one_error_line(r) and not (tmp_path / "o").exists()


def test_a_featureless_photo_is_warned_about_as_by_depth(runner, tmp_path):
    from make3d.io.images import write_image

    grey = tmp_path / "grey.png"
    write_image(grey, np.full((120, 160, 3), 0.5, np.float32))
    r = runner.invoke(cli, ["mesh", str(grey), "--out", str(tmp_path / "o") + "/", "--json"])
    assert r.exit_code == 0, r.output
    assert "warning" in r.stderr and "featureless" in r.stderr
    assert json.loads(r.stdout)["superpixels"] < 10


def test_unwritable_path(runner, tmp_path):
    src = _planes(tmp_path)
    blocker = tmp_path / "a_file"
    blocker.write_text("")
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(blocker / "m.glb")])
    assert r.exit_code == 2 and "cannot create" in _one_error_line(r)
    # a folder that exists but where the file cannot be made (a directory is in the way)
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "scene.mtl").mkdir()
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "out"), "--format",
                            "obj"])
    assert r.exit_code == 1 and "scene.mtl" in _one_error_line(r)
    assert os.listdir(tmp_path / "out") == ["scene.mtl"]


def test_missing_texture_and_output_over_input(runner, tmp_path):
    src = _planes(tmp_path, photo=False)
    r = runner.invoke(cli, ["mesh", str(src)])
    assert r.exit_code == 1 and "--photo" in _one_error_line(r)
    photo = tmp_path / "p.ply"
    photo.write_bytes(b"x")
    r = runner.invoke(cli, ["mesh", str(photo), "--format", "ply"])
    assert r.exit_code == 1 and "would replace the input" in _one_error_line(r)


# --------------------------------------------------------------------------- from a photo

def test_photo_to_mesh_with_preview_and_flythrough(runner, photo_path, tmp_path):
    out = tmp_path / "scene.obj"
    r = runner.invoke(cli, ["mesh", str(photo_path), "--out", str(out), "--preview",
                            str(tmp_path / "view.png"), "--flythrough", str(tmp_path / "fly"),
                            "--frames", "3", "--json"])
    assert r.exit_code == 0, r.output
    (line,) = _json_lines(r)
    back = read_mesh(out)
    assert len(back.vertices) == line["vertices"]
    assert back.visual.material.image.size == (192, 144)
    from PIL import Image
    view = np.asarray(Image.open(tmp_path / "view.png"))
    assert view.shape == (600, 800, 3) and view.std() > 5
    frames = sorted(os.listdir(tmp_path / "fly"))
    assert frames == ["scene_0000.png", "scene_0001.png", "scene_0002.png"]


def test_stdout_carries_json_only(tmp_path):
    """pybullet prints a banner from C: the JSON line must be all that reaches stdout."""
    src = _planes(tmp_path)
    r = subprocess.run([sys.executable, "-m", "make3d", "mesh", str(src), "--out",
                        str(tmp_path / "m.glb"), "--preview", str(tmp_path / "v.png"),
                        "--json"], capture_output=True, text=True, timeout=120,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["faces"] > 0
    assert "pybullet" not in r.stderr


# --------------------------------------------------------------------------- rendering

def test_render_from_the_photo_viewpoint_is_the_photo():
    from make3d.sim.meshview import MeshView, preview_pose

    k = CameraIntrinsics.from_fov(80, 60, 60.0)
    lab = np.zeros((60, 80), np.int32)
    lab[15:45, 20:50] = 1
    m = mesh_from_planes(lab, [[0.0, 0.0, 0.25], [0.0, 0.0, 0.5]], k, step=1)
    rng = np.random.default_rng(3)
    tex = np.kron(rng.integers(0, 256, (15, 20, 3)), np.ones((4, 4, 1))).astype(np.uint8)
    with MeshView(m, tex) as view:
        rgb, depth = view.render(np.eye(4), k)
        assert np.abs(rgb.astype(int) - tex).mean() < 3
        np.testing.assert_allclose(depth[lab == 0], 4.0, rtol=1e-3)
        np.testing.assert_allclose(depth[lab == 1], 2.0, rtol=1e-3)
        moved, _ = view.render(preview_pose(m), k, background=(255, 0, 255))
    assert np.abs(moved.astype(int) - tex).mean() > 10          # the view changed
    hole = (moved == [255, 0, 255]).all(axis=-1)
    assert 0 < hole.mean() < 0.3                                 # disocclusion behind the box
    np.testing.assert_allclose(project_uv(m.vertices, k), m.uv, atol=1e-9)


def test_preview_pose_orbits_the_median_depth():
    from make3d.sim.meshview import flythrough_poses, preview_pose

    k = CameraIntrinsics.from_fov(40, 30, 60.0)
    m = mesh_from_planes(np.zeros((30, 40), np.int32), [[0, 0, 0.25]], k)
    T = preview_pose(m, 15.0, 0.1)
    pivot = np.array([0, 0, 4.0, 1.0])
    cam = np.linalg.inv(T) @ pivot                    # the pivot stays on the new optical axis
    assert abs(cam[0]) < 1e-9 and abs(cam[1]) < 1e-9 and cam[2] == pytest.approx(3.6)
    assert T[0, 3] > 0                                # moved to the right
    poses = flythrough_poses(m, 8)
    np.testing.assert_allclose(poses[0], np.eye(4), atol=1e-12)
    assert len(poses) == 8


# --------------------------------------------------------------------------- benchmarks

def _bench(name):
    spec = importlib.util.spec_from_file_location(name, ROOT / "bench" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _synth_folder(folder, n=2, W=96, H=72):
    """A tiny make3d synth folder: a box in front of a wall over a ground plane."""
    from make3d.io.datasets import write_synth_index, write_synth_sample

    k = CameraIntrinsics.from_fov(W, H, 60.0)
    r, c = np.mgrid[0:H, 0:W]
    y = (r - k.cy) / k.fy
    for i in range(n):
        with np.errstate(divide="ignore", invalid="ignore"):
            zg = np.where(y > 0, 1.5 / y, np.inf)
        z = np.where(zg < 8.0, zg, 8.0)
        box = (r > 20 + 3 * i) & (r < 50) & (c > 30) & (c < 70 - 5 * i)
        z[box] = 3.0
        img = np.where(box[..., None], [0.8, 0.2, 0.1], np.where(
            (zg < 8.0)[..., None], [0.3, 0.5, 0.2], [0.6, 0.6, 0.7]))
        img = np.clip(img + 0.1 * np.sin(c / 3.0)[..., None] * np.cos(r / 4.0)[..., None],
                      0, 1)
        write_synth_sample(folder, i, img.astype(np.float32), z.astype(np.float32), k)
    write_synth_index(folder, world="test-box", count=n)


def test_mesh_accuracy_bench_on_a_tiny_synth_folder(tmp_path, capsys):
    _synth_folder(tmp_path)
    rows = _bench("mesh_accuracy").main([str(tmp_path)])
    assert len(rows) == 2
    for r in rows:
        assert r["faces"] > 0 and r["oracle_median_m"] < 0.01
        assert r["oracle_spanning"] <= r["spanning_joined"] or r["spanning_joined"] == 0
        assert np.isfinite(r["mesh_median_m"]) and np.isfinite(r["depth_median_m"])
    out = capsys.readouterr().out
    assert "median" in out and "span@join" in out


def test_mesh_speed_bench_runs(tmp_path, capsys):
    rows = _bench("mesh_speed").main(["--runs", "1", "--size", "160x120", "--json"])
    assert set(rows) == {"glb", "gltf", "obj", "ply", "wrl"}
    assert all(r["total_s"] > 0 and r["faces"] > 0 for r in rows.values())
    assert json.loads(capsys.readouterr().out.strip())["formats"]["glb"]["mb"] > 0


# --------------------------------------------------------------------------- the MRF's y_ij

def test_the_mrf_y_in_a_planes_file_opens_boundaries(runner, tmp_path):
    """2 m beside 2.1 m (a 5% gap, joined by the gap test): y decides."""
    k = CameraIntrinsics.from_fov(96, 64, 60.0)
    lab = np.zeros((64, 96), np.int32)
    lab[:, 48:] = 1
    near = np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1 / 2.1]])
    src = _planes(tmp_path, labels=lab, alpha=near)
    # (the texture is noise, a strong edge everywhere, which would open the 5% gap itself)
    args = ["mesh", str(src), "--out", str(tmp_path / "m.glb"), "--json", "--overwrite",
            "--no-image-edges"]

    def run(y, *extra):
        write_planes(src, labels=lab, alpha=near, intrinsics=k, image_shape=(128, 192),
                     extra={"edges": np.array([[0, 1]]), "y": np.array([y])})
        r = runner.invoke(cli, args + list(extra))
        assert r.exit_code == 0, r.output
        return _json_lines(r)[0]

    low = run(0.2)
    assert low["open_nodes"] > 0 and low["y_open_nodes"] == low["open_nodes"]
    assert run(0.9)["open_nodes"] == 0
    assert run(0.2, "--occlusion-y", "0")["open_nodes"] == 0
    assert run(0.9, "--occlusion-y", "0.95")["y_open_nodes"] == low["open_nodes"]
    # edges and y that do not match: one line, exit 1, no file
    write_planes(src, labels=lab, alpha=near, intrinsics=k, image_shape=(128, 192),
                 extra={"edges": np.array([[0, 1]]), "y": np.array([0.2, 0.3])})
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "bad.glb")])
    assert r.exit_code == 1 and "do not match" in _one_error_line(r)
    assert not (tmp_path / "bad.glb").exists()
    r = runner.invoke(cli, args + ["--occlusion-y", "1.5"])
    assert r.exit_code == 2


def test_the_photo_edges_set_the_gap(runner, tmp_path):
    """2 m beside 2.14 m (7%, joined by the gap test) and 2.4 m (20%, open by it)."""
    k = CameraIntrinsics.from_fov(96, 64, 60.0)
    lab = np.zeros((64, 96), np.int32)
    lab[:, 48:] = 1
    src = _planes(tmp_path, labels=lab, photo=False)
    photo = tmp_path / "scene.png"
    args = ["mesh", str(src), "--out", str(tmp_path / "m.glb"), "--json", "--overwrite"]

    def run(right_z, texture, *extra):
        write_planes(src, labels=lab, alpha=np.array([[0.0, 0.0, 0.5], [0.0, 0.0, 1 / right_z]]),
                     intrinsics=k, image_shape=(128, 192))
        write_image(photo, texture)
        r = runner.invoke(cli, args + list(extra))
        assert r.exit_code == 0, r.output
        return _json_lines(r)[0]

    edge = np.full((128, 192, 3), 0.2, np.float32)
    edge[:, 96:] = 0.8                              # a strong edge on the boundary
    flat = np.full((128, 192, 3), 0.5, np.float32)  # no edge at all
    assert run(2.14, flat)["open_nodes"] == 0
    opened = run(2.14, edge)
    assert opened["open_nodes"] == opened["edge_open_nodes"] > 0
    assert run(2.14, edge, "--no-image-edges")["open_nodes"] == 0
    joined = run(2.4, flat)
    assert joined["open_nodes"] == 0 and joined["flat_joined_nodes"] > 0
    assert run(2.4, flat, "--no-image-edges")["open_nodes"] > 0
    assert run(2.4, edge)["open_nodes"] > 0


def test_planes_files_from_make3d_depth_carry_y_to_the_mesh(runner, photo_path, tmp_path):
    from make3d.core.mesh import build_mesh
    from make3d.core.model import DEFAULT_SETTINGS
    from make3d.io.depthmaps import read_planes
    from make3d.io.images import read_image

    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path / "d")])
    assert r.exit_code == 0, r.output
    src = tmp_path / "d" / "scene.planes.npz"
    pl = read_planes(src)
    edges, y = pl.extra["edges"], pl.extra["y"]
    assert edges.shape == (len(y), 2) and len(y) > 0 and ((y > 0) & (y < 1)).all()
    # y = 1 calls every boundary an occlusion: every listed pair with a gap opens
    lines = {}
    for name, inp in (("planes", src), ("photo", photo_path)):
        r = runner.invoke(cli, ["mesh", str(inp), "--out", str(tmp_path / f"{name}.glb"),
                                "--photo", str(photo_path), "--occlusion-y", "1", "--json"])
        assert r.exit_code == 0, r.output
        lines[name] = _json_lines(r)[0]
    want = build_mesh(pl.labels, pl.alpha, pl.intrinsics, edges=edges, y=y, occlusion_y=1.0,
                      sky="backdrop", min_depth=DEFAULT_SETTINGS["min_depth"],
                      max_depth=DEFAULT_SETTINGS["max_depth"],
                      image=read_image(photo_path).image)
    assert want.stats["y_open_nodes"] > 0
    for line in lines.values():      # the plane file and the photo give the same mesh
        assert line["y_open_nodes"] == want.stats["y_open_nodes"]
        assert line["open_nodes"] == want.stats["open_nodes"]
        assert line["edge_open_nodes"] == want.stats["edge_open_nodes"]
        assert line["flat_joined_nodes"] == want.stats["flat_joined_nodes"]
        assert line["vertices"] == want.n_vertices
    off = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "off.glb"),
                              "--occlusion-y", "0", "--json"])
    assert _json_lines(off)[0]["y_open_nodes"] == 0


# ------------------------------------------------------------------ existing and clashing outputs

def test_partial_outputs_are_kept_without_overwrite(runner, tmp_path):
    """A model any of whose files exists is skipped, naming one; nothing is replaced."""
    a, b = _planes(tmp_path, "a"), _planes(tmp_path, "b", alpha=np.array(
        [[0.0, 0.0, 0.4], [0.0, 0.0, 0.2]]))
    out = tmp_path / "o" / "s.obj"
    assert runner.invoke(cli, ["mesh", str(a), "--out", str(out)]).exit_code == 0
    (tmp_path / "o" / "s_obj_texture.jpg").unlink()
    stamp = out.stat().st_mtime_ns
    r = runner.invoke(cli, ["mesh", str(b), "--out", str(out)])
    assert r.exit_code == 0 and "skipped" in r.stderr and "s.obj" in r.stderr, r.output
    assert out.stat().st_mtime_ns == stamp and not (tmp_path / "o" / "s_obj_texture.jpg").exists()
    # a preview asked for now does not complete an earlier run either
    r = runner.invoke(cli, ["mesh", str(a), "--out", str(out), "--preview",
                            str(tmp_path / "v.png")])
    assert r.exit_code == 0 and "skipped" in r.stderr and not (tmp_path / "v.png").exists()


def test_overwrite_removes_the_old_runs_other_outputs(runner, tmp_path):
    src = _planes(tmp_path)
    out, fly = tmp_path / "o" / "s.obj", tmp_path / "fly"
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out), "--flythrough", str(fly),
                            "--frames", "3"])
    assert r.exit_code == 0, r.output
    (fly / "other_0005.png").write_bytes(b"x")       # another model's frame: kept
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out), "--flythrough", str(fly),
                            "--frames", "2", "--point-cloud", "--overwrite"])
    assert r.exit_code == 0, r.output
    assert os.listdir(tmp_path / "o") == ["s.obj"]   # no .mtl or texture of the old mesh
    assert sorted(os.listdir(fly)) == ["other_0005.png", "s_0000.png", "s_0001.png"]


def test_inputs_with_the_same_output_names(runner, tmp_path):
    """The first input keeps the name; a later one fails naming both, the batch goes on."""
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = _planes(tmp_path / "a", "x"), _planes(tmp_path / "b", "x")
    c = _planes(tmp_path / "b", "c")
    out = tmp_path / "o"
    for extra in ([], ["--overwrite"]):
        r = runner.invoke(cli, ["mesh", str(a), str(b), str(c), "--out", str(out), "--json"]
                          + extra)
        assert r.exit_code == 1, r.output
        errors = [ln for ln in r.stderr.splitlines() if ln.startswith("make3d: error:")]
        assert len(errors) == 1 and str(a) in errors[0] and str(b) in errors[0]
        assert [("error" in x) for x in _json_lines(r)] == [False, True, False]
    assert sorted(os.listdir(out)) == ["c.glb", "x.glb"]
    # beside the inputs the models differ, but their previews in one folder would not
    r = runner.invoke(cli, ["mesh", str(a), str(b), "--preview", str(tmp_path / "views")])
    assert r.exit_code == 1 and "x.view.png" in r.stderr and str(a) in r.stderr
    assert (tmp_path / "a" / "x.glb").exists() and not (tmp_path / "b" / "x.glb").exists()


def test_nothing_is_written_when_the_preview_cannot_be(runner, tmp_path, monkeypatch):
    """The preview folder is tried before building, and all files appear together or none."""
    import tempfile

    src = _planes(tmp_path)
    views = tmp_path / "views"
    views.mkdir()
    real = tempfile.mkstemp

    def refuse(*args, dir=None, **kw):  # like /sys: os.access says yes, creating a file fails
        if dir is not None and Path(dir).resolve() == views.resolve():
            raise PermissionError(13, "Permission denied")
        return real(*args, dir=dir, **kw)

    monkeypatch.setattr(tempfile, "mkstemp", refuse)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "ok.glb"), "--preview",
                            str(views / "v.png")])
    assert r.exit_code == 2 and "views" in _one_error_line(r)   # an unusable folder option
    assert not (tmp_path / "ok.glb").exists()
    monkeypatch.undo()

    import make3d.sim.meshview as meshview
    from make3d.errors import InvalidInputError

    def broken(*args, **kw):
        raise InvalidInputError("the renderer broke")

    monkeypatch.setattr(meshview, "render_preview", broken)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "ok.glb"), "--preview",
                            str(views / "v.png")])
    assert r.exit_code == 1 and "renderer broke" in _one_error_line(r)
    assert not (tmp_path / "ok.glb").exists() and os.listdir(views) == []
    assert sorted(os.listdir(tmp_path)) == ["scene.planes.npz", "scene.png", "views"]


def test_a_failed_run_leaves_no_output_folders(runner, photo_path, tmp_path):
    m = tmp_path / "broken.npz"
    m.write_bytes(b"PK\x03\x04 definitely not a model")
    new = tmp_path / "new"
    r = runner.invoke(cli, ["mesh", str(photo_path), "--model", str(m), "--out",
                            str(new / "o"), "--flythrough", str(new / "fly"), "--preview",
                            str(new / "v" / "view.png")])
    assert r.exit_code == 1 and "broken.npz" in r.stderr and not new.exists()
    bad = tmp_path / "old.planes.npz"
    np.savez(bad, labels=np.zeros((4, 4), np.int32), alpha=np.zeros((1, 3)),
             meta=np.array(json.dumps({"format": "make3d-planes", "version": 0})))
    r = runner.invoke(cli, ["mesh", str(bad), "--out", str(new / "o")])
    assert r.exit_code == 1 and not new.exists()


def test_out_file_and_format_must_agree(runner, tmp_path):
    """Regression: --out x.glb --format obj silently wrote a glb."""
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "x.glb"), "--format",
                            "obj"])
    assert r.exit_code == 2 and "--format is obj" in _one_error_line(r)
    assert not list(tmp_path.glob("x*"))
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "x.PLY"), "--format",
                            "ply", "--point-cloud"])   # agreeing: fine, whatever the case
    assert r.exit_code == 0, r.output


def test_max_faces_and_grid_step_shape_a_point_cloud(runner, tmp_path):
    """Regression: --point-cloud ignored --max-faces (and --grid-step); they now cap the
    points and space them."""
    src = _planes(tmp_path)                              # 96 x 64 labels
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "few.ply"),
                            "--point-cloud", "--max-faces", "100", "--json"])
    assert r.exit_code == 0, r.output
    assert 0 < _json_lines(r)[0]["points"] <= 100
    assert len(read_mesh(tmp_path / "few.ply").vertices) == _json_lines(r)[0]["points"]
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "step.ply"),
                            "--point-cloud", "--grid-step", "8", "--json"])
    assert r.exit_code == 0 and _json_lines(r)[0]["points"] == 12 * 8, r.output


def test_outputs_written_meanwhile_by_another_run_are_kept(runner, tmp_path, monkeypatch):
    """An output that appears after the skip check (another run) is not replaced: the input
    is skipped and none of this run's files stays."""
    import make3d.io.meshes as meshes

    src = _planes(tmp_path)
    out = tmp_path / "o" / "m.ply"
    real = meshes.write_point_cloud

    def and_another_run(path, cloud, **kw):
        real(path, cloud, **kw)
        out.write_bytes(b"the other run's")

    monkeypatch.setattr(meshes, "write_point_cloud", and_another_run)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out), "--point-cloud"])
    assert r.exit_code == 0, r.output
    assert "skipped" in r.stderr and "m.ply was written meanwhile" in r.stderr
    assert os.listdir(out.parent) == ["m.ply"] and out.read_bytes() == b"the other run's"


def test_mesh_of_a_strip_photo_textured_from_its_preview(runner, photo_path, tmp_path):
    # a 3000x20 strip: its depth preview keeps 16 rows (not 8), so with the photo gone the
    # mesh is textured from the preview's photo half
    from PIL import Image

    strip = tmp_path / "s.png"
    with Image.open(photo_path) as im:
        im.resize((3000, 20)).save(strip)
    r = runner.invoke(cli, ["depth", str(strip), "--out", str(tmp_path / "d")])
    assert r.exit_code == 0, r.output
    with Image.open(tmp_path / "d" / "s.preview.png") as im:
        assert im.height >= 16
    strip.unlink()
    r = runner.invoke(cli, ["mesh", str(tmp_path / "d" / "s.planes.npz"), "--out",
                            str(tmp_path / "s.glb"), "--json"])
    assert r.exit_code == 0, r.output
    assert json.loads(r.stdout.strip().splitlines()[-1])["texture"].endswith("s.preview.png")


def test_options_that_cannot_apply_are_said_and_nan_gaps_refused(runner, tmp_path):
    planes = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(planes), "--out", str(tmp_path / "a.glb"),
                            "--focal-px", "1000"])
    assert r.exit_code == 0, r.output
    assert ("make3d: warning: --focal-px applies to photos only; plane files keep the camera "
            "and planes make3d depth gave them") in r.stderr
    for flag in ("--occlusion-gap", "--occlusion-y"):
        r = runner.invoke(cli, ["mesh", str(planes), "--out", str(tmp_path / "b.glb"), flag,
                                "nan"])
        assert r.exit_code == 2 and "must be" in r.stderr
    assert not (tmp_path / "b.glb").exists()


def test_point_cloud_preview_and_flythrough_show_the_points(runner, tmp_path):
    """--point-cloud --preview rendered the triangle mesh (the photo's every pixel), not the
    points written (mesh-fix defect 1): every drawn pixel must have the colour of a point."""
    from PIL import Image
    from scipy.spatial import cKDTree

    src = _planes(tmp_path)
    out = tmp_path / "pc.ply"
    r = runner.invoke(cli, ["mesh", str(src), "--point-cloud", "--grid-step", "8", "--out",
                            str(out), "--preview", str(tmp_path / "v.png"), "--flythrough",
                            str(tmp_path / "fly"), "--frames", "2", "--json"])
    assert r.exit_code == 0, r.output
    (line,) = _json_lines(r)
    assert "faces" not in line and line["points"] == 12 * 8
    colors = np.unique(np.asarray(read_mesh(out).visual.vertex_colors)[:, :3], axis=0)
    for png in [tmp_path / "v.png", *sorted((tmp_path / "fly").iterdir())]:
        view = np.asarray(Image.open(png))[:, :, :3].reshape(-1, 3).astype(int)
        drawn = view[(view != 0).any(axis=1)]
        assert len(drawn) > 0.3 * len(view), png        # the points cover most of the view
        off = cKDTree(colors).query(drawn, p=np.inf)[0]
        assert np.percentile(off, 99) <= 3, png          # in the points' own colours


def test_tiny_max_faces_give_a_valid_textured_model_or_name_the_budget(runner, tmp_path):
    """--max-faces 2 or 3 (mesh-fix defect 2): a valid model with a texture, never more faces
    than asked; where the coarse grid would see only sky (a scene with sky in the middle
    used to fail with "no valid depth"), one error line naming the budget that works."""
    import trimesh

    (tmp_path / "a").mkdir()
    src = _planes(tmp_path / "a")
    for n in (2, 3):
        for fmt in ("glb", "obj", "wrl"):
            out = tmp_path / f"m{n}.{fmt}"
            r = runner.invoke(cli, ["mesh", str(src), "--max-faces", str(n), "--out", str(out)])
            assert r.exit_code == 0, r.output
            back = read_mesh(out)
            assert 1 <= len(back.faces) <= n and back.area_faces.min() > 1e-6
            assert _has_texture(back), fmt
            if fmt != "wrl":    # trimesh has no VRML reader; read_mesh reads it
                assert len(trimesh.load(out, force="mesh").faces) == len(back.faces)
    lab = np.zeros((64, 96), np.int32)
    lab[:, 48:] = 1
    lab[16:48, 24:72] = -1         # no plane at the centre: a 1-cell grid is all sky
    (tmp_path / "b").mkdir()
    sky = _planes(tmp_path / "b", labels=lab)
    r = runner.invoke(cli, ["mesh", str(sky), "--max-faces", "2", "--out",
                            str(tmp_path / "s.glb")])
    assert r.exit_code == 1 and "Traceback" not in r.output
    msg = _one_error_line(r)
    assert "too few" in msg and "allow at least 4 faces (--max-faces)" in msg
    assert not (tmp_path / "s.glb").exists()
    r = runner.invoke(cli, ["mesh", str(sky), "--max-faces", "4", "--out",
                            str(tmp_path / "s.glb")])
    assert r.exit_code == 0, r.output
    assert 1 <= len(read_mesh(tmp_path / "s.glb").faces) <= 4


def _has_texture(loaded):
    mat = getattr(loaded.visual, "material", None)
    img = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
    return loaded.visual.kind == "texture" and img is not None and min(img.size) > 0


def test_obj_and_wrl_of_one_name_keep_their_own_textures(runner, tmp_path):
    """scene.obj and scene.wrl in one folder shared scene_texture.jpg, so the second run
    (with --overwrite) replaced, and a later point cloud removed, the first's texture
    (mesh-fix defect 3)."""
    src = _planes(tmp_path)
    out = tmp_path / "o"
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out / "scene.obj"),
                            "--texture-size", "64"])
    assert r.exit_code == 0, r.output
    obj_tex = (out / "scene_obj_texture.jpg").read_bytes()
    for extra in ([], ["--overwrite"]):
        r = runner.invoke(cli, ["mesh", str(src), "--out", str(out / "scene.wrl"),
                                "--texture-size", "32", *extra])
        assert r.exit_code == 0 and "skipped" not in r.stderr, r.output
    assert sorted(os.listdir(out)) == ["scene.mtl", "scene.obj", "scene.wrl",
                                       "scene_obj_texture.jpg", "scene_wrl_texture.jpg"]
    assert (out / "scene_obj_texture.jpg").read_bytes() == obj_tex
    assert read_mesh(out / "scene.obj").visual.material.image.size == (64, 43)
    assert read_mesh(out / "scene.wrl").visual.material.image.size == (32, 21)
    # a point cloud over scene.obj takes away the obj's texture only
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(out / "scene.obj"),
                            "--point-cloud", "--overwrite"])
    assert r.exit_code == 0, r.output
    assert sorted(os.listdir(out)) == ["scene.obj", "scene.wrl", "scene_wrl_texture.jpg"]
    assert _has_texture(read_mesh(out / "scene.wrl"))


def test_the_model_describes_the_photos_camera_not_the_working_copys(runner, tmp_path):
    """The glTF camera extras and the VRML WorldInfo gave the K and size of the planes'
    working copy (96 x 64 here) instead of the photo's (192 x 128; mesh-fix defect 4)."""
    import re

    src = _planes(tmp_path)          # labels 96 x 64 of a 192 x 128 photo, 60 degrees wide
    k = CameraIntrinsics.from_fov(96, 64, 60.0)
    photo_k = CameraIntrinsics.from_fov(192, 128, 60.0)
    for fmt, pc in (("gltf", False), ("wrl", False), ("glb", True)):
        out = tmp_path / f"m{int(pc)}.{fmt}"
        args = ["mesh", str(src), "--out", str(out)] + (["--point-cloud"] if pc else [])
        assert runner.invoke(cli, args).exit_code == 0
        if fmt == "wrl":
            text = out.read_text()
            assert '"size 192x128"' in text
            K = np.array(json.loads(re.search(r'"K (\[\[.*?\]\])"', text).group(1)))
            fov = float(re.search(r"fieldOfView ([0-9.]+)", text).group(1))
            assert fov == pytest.approx(2 * np.arctan(64 / (2 * k.fy)), abs=1e-6)
        else:
            if fmt == "glb":
                from make3d.io.meshes import _glb_split
                tree = _glb_split(out.read_bytes())[0]
            else:
                tree = json.loads(out.read_text())
            meta = tree["scenes"][0]["extras"]["make3d"]
            assert (meta["width"], meta["height"]) == (192, 128)
            K = np.array(meta["K"])
            (cam,) = tree["cameras"]
            assert cam["perspective"]["yfov"] == pytest.approx(2 * np.arctan(32 / k.fy))
            assert cam["perspective"]["aspectRatio"] == pytest.approx(1.5)
        np.testing.assert_allclose(K, photo_k.K, rtol=1e-9)


def test_preview_without_pybullet_fails_before_any_model(runner, tmp_path, monkeypatch):
    """Without pybullet, --preview is refused up front in one line: no model is built."""
    import make3d.sim.camera
    from make3d.errors import DependencyNotInstalled

    def missing():
        raise DependencyNotInstalled("pybullet is not installed; run: pip install pybullet")

    monkeypatch.setattr(make3d.sim.camera, "import_pybullet", missing)
    src = _planes(tmp_path)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "m.glb"),
                            "--preview", str(tmp_path / "v.png")])
    assert r.exit_code == 1
    assert r.stderr.count("\n") == 1 and "pip install pybullet" in r.stderr
    assert "Traceback" not in r.output
    assert not (tmp_path / "m.glb").exists() and not (tmp_path / "v.png").exists()


def test_outputs_never_replace_the_texture_photo_nor_each_other(runner, tmp_path):
    """Audit 2026-12-22: --photo that was the model's own texture file was overwritten with
    --overwrite, and a --preview named as a fly-through frame was silently replaced by it."""
    src = _planes(tmp_path)
    photo = tmp_path / "q_obj_texture.jpg"
    write_image(photo, np.full((64, 96, 3), 90, np.uint8))
    before = photo.read_bytes()
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "q.obj"), "--photo",
                            str(photo), "--overwrite"])
    assert r.exit_code == 1
    assert "would replace the photo that textures it" in _one_error_line(r)
    assert photo.read_bytes() == before and not (tmp_path / "q.obj").exists()
    fly = tmp_path / "fly"
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "c.glb"), "--preview",
                            str(fly / "c_0000.png"), "--flythrough", str(fly), "--frames", "2"])
    assert r.exit_code == 1
    assert "named both as the preview and as a fly-through frame" in _one_error_line(r)
    assert not (tmp_path / "c.glb").exists() and not list(fly.glob("*.png"))


def test_a_point_cloud_too_coarse_for_the_scene_says_so(runner, tmp_path):
    """A sampling grid that misses every valid pixel was reported as 'no valid depth'."""
    lab = np.full((64, 96), -1, np.int32)
    lab[28:36, 44:52] = 0          # a small patch of scene in a photo of sky
    src = _planes(tmp_path, labels=lab, alpha=np.array([[0.0, 0.0, 0.5]]))
    out = tmp_path / "pc.ply"
    r = runner.invoke(cli, ["mesh", str(src), "--point-cloud", "--grid-step", "64", "--sky",
                            "drop", "--out", str(out)])
    assert r.exit_code == 1 and "smaller --grid-step" in _one_error_line(r)
    assert not out.exists()
    r = runner.invoke(cli, ["mesh", str(src), "--point-cloud", "--grid-step", "4", "--sky",
                            "drop", "--out", str(out)])
    assert r.exit_code == 0, r.output
    lab[:] = -1                    # no scene at all: that is still 'no valid depth'
    (tmp_path / "b").mkdir()
    src = _planes(tmp_path / "b", labels=lab, alpha=np.array([[0.0, 0.0, 0.5]]))
    r = runner.invoke(cli, ["mesh", str(src), "--point-cloud", "--out", str(tmp_path / "n.ply")])
    assert r.exit_code == 1 and "has no valid depth" in _one_error_line(r)


@pytest.mark.parametrize("key, value, says", [
    ("max_depth", "x", "max_depth 'x' is not a depth"),
    ("max_depth", 0.0, "min_depth 0.0 is not below max_depth 0.0"),
    ("image_shape", [0, 0], "image_shape [0, 0] is not a photo's size"),
    ("version", "1", "version '1'"),
])
def test_hand_edited_planes_metadata_is_one_clear_line(runner, tmp_path, key, value, says):
    """Audit 2026-12-22: a max_depth of "x" was an internal error, image_shape [0, 0] gave a
    warning and then an error, a version "1" read as 'version 1; this make3d reads 1'."""
    src = _planes(tmp_path)
    z = dict(np.load(src))
    meta = json.loads(str(z["meta"]))
    meta[key] = value
    z["meta"] = np.array(json.dumps(meta))
    np.savez(src, **z)
    r = runner.invoke(cli, ["mesh", str(src), "--out", str(tmp_path / "o.glb")])
    assert r.exit_code == 1 and says in _one_error_line(r)
    assert not (tmp_path / "o.glb").exists()


def test_make3d_depth_outputs_are_not_meshed_as_photos(runner, tmp_path):
    """`make3d mesh d/*` meshed NAME.depth.png as if it were a photo (audit 2026-12-22)."""
    src = _planes(tmp_path)
    for name in ("scene.depth.png", "scene.preview.png"):
        write_image(tmp_path / name, np.zeros((64, 96), np.uint16))
    r = runner.invoke(cli, ["mesh", str(tmp_path / "scene.depth.png"), str(src),
                            str(tmp_path / "scene.preview.png"), "--out", str(tmp_path / "m")])
    assert r.exit_code == 1
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln]
    assert len(errors) == 2 and all(f"mesh {src}" in ln for ln in errors), r.stderr
    assert [p.name for p in (tmp_path / "m").iterdir()] == ["scene.glb"]


def test_verbose_mesh_prints_its_stage_times_and_an_existing_folder_is_a_folder(runner,
                                                                                tmp_path):
    src = _planes(tmp_path)
    folder = tmp_path / "looks_like.glb"
    folder.mkdir()
    r = runner.invoke(cli, ["-v", "mesh", str(src), "--out", str(folder), "--json"])
    assert r.exit_code == 0, r.output
    assert "stages: read " in r.stderr and ", build " in r.stderr and ", write " in r.stderr
    assert set(_json_lines(r)[0]["timings"]) == {"read", "build", "write"}
    assert (folder / "scene.glb").is_file()
