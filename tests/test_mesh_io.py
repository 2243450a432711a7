"""make3d.io.meshes: every format reloads with trimesh (same vertices, a texture), atomically."""

import json
import os
from pathlib import Path
import shutil
import struct
import subprocess
import sys

import numpy as np
import pytest

from make3d.core.camera import CameraIntrinsics
from make3d.core.mesh import mesh_from_planes, point_cloud_from_planes, to_y_up
from make3d.errors import DependencyNotInstalled, FormatError, InvalidInputError
from make3d.io.depthmaps import read_planes, write_planes
from make3d.io.images import write_image
from make3d.io.meshes import (MESH_FORMATS, encode_texture, mesh_format, output_files,
                              read_mesh, texture_for_planes, write_mesh, write_point_cloud)

FORMATS = sorted(MESH_FORMATS.values())


@pytest.fixture
def scene():
    """Two planes at 2 m and 4 m (an occlusion between them), some sky, and a photo."""
    k = CameraIntrinsics.from_fov(64, 48, 60.0)
    lab = np.zeros((48, 64), np.int32)
    lab[:, 32:] = 1
    lab[:6] = -1
    alpha = np.array([[0.0, 0.05, 0.5], [0.0, 0.0, 0.25]])
    rng = np.random.default_rng(5)
    photo = rng.random((96, 128, 3)).astype(np.float32)   # the photo: twice the label grid
    mesh = mesh_from_planes(lab, alpha, k, step=2, sky="backdrop", backdrop_depth=20.0)
    return k, lab, alpha, photo, mesh


def _texture_size(loaded):
    vis = loaded.visual
    mat = vis.material
    img = getattr(mat, "baseColorTexture", None) or getattr(mat, "image", None)
    return None if img is None else img.size


@pytest.mark.parametrize("fmt", FORMATS)
def test_every_format_reloads_with_the_same_vertices_and_a_texture(scene, tmp_path, fmt):
    k, lab, alpha, photo, mesh = scene
    files = write_mesh(tmp_path / f"scene.{fmt}", mesh, photo)
    assert files == output_files(tmp_path / f"scene.{fmt}")
    assert all(f.is_file() for f in files)
    assert sorted(os.listdir(tmp_path)) == sorted(f.name for f in files)   # no temp files
    back = read_mesh(files[0])
    assert len(back.vertices) == mesh.n_vertices and len(back.faces) == mesh.n_faces
    np.testing.assert_array_equal(back.faces, mesh.faces)
    np.testing.assert_allclose(back.vertices, to_y_up(mesh.vertices), atol=2e-6)
    if fmt == "ply":
        colours = back.visual.vertex_colors[:, :3]
        from make3d.core.mesh import sample_colors
        np.testing.assert_array_equal(colours, sample_colors(photo, mesh.uv))
    else:
        assert _texture_size(back) == (128, 96)
        np.testing.assert_allclose(back.visual.uv, mesh.uv, atol=2e-6)


def test_gltf_has_the_camera_unlit_material_and_frame(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    path = write_mesh(tmp_path / "scene.glb", mesh, photo)[0]
    data = path.read_bytes()
    assert data[:4] == b"glTF" and struct.unpack("<I", data[8:12])[0] == len(data)
    n = struct.unpack("<I", data[12:16])[0]
    tree = json.loads(data[20:20 + n])
    cam = tree["cameras"][0]["perspective"]
    assert cam["yfov"] == pytest.approx(2 * np.arctan(k.height / (2 * k.fy)))
    assert cam["aspectRatio"] == pytest.approx(np.tan(np.arctan(k.width / (2 * k.fx)))
                                               / np.tan(np.arctan(k.height / (2 * k.fy))))
    node = [nd for nd in tree["nodes"] if "camera" in nd][0]
    # the camera node sits at the origin looking down -Z: no transform at all
    assert not {"matrix", "translation", "rotation"} & set(node) or \
        np.allclose(node.get("matrix", np.eye(4).ravel()), np.eye(4).ravel())
    assert "KHR_materials_unlit" in tree["extensionsUsed"]
    assert tree["images"][0]["mimeType"] == "image/jpeg"
    meta = tree["scenes"][0]["extras"]["make3d"]
    np.testing.assert_allclose(meta["K"], k.K)
    # +Y up: the scene is in front of the camera, at negative z
    back = read_mesh(path)
    assert (back.vertices[:, 2] < 0).all()
    import trimesh
    loaded = trimesh.load(path)
    assert loaded.camera is not None
    np.testing.assert_allclose(loaded.camera_transform, np.eye(4), atol=1e-9)


#: The Khronos glTF validator from the npm registry (pinned: the same checks every run).
GLTF_VALIDATOR = "gltf-validator@2.0.0-dev.3.10"


def _has_validator(node, folder):
    r = subprocess.run([node, "-e", "require.resolve('gltf-validator')"], cwd=folder,
                       capture_output=True)
    return r.returncode == 0


@pytest.fixture(scope="module")
def gltf_validator(tmp_path_factory):
    """(node, folder holding gltf-validator): from MAKE3D_GLTF_VALIDATOR (the parent of an
    ``npm install gltf-validator``'s node_modules), else installed with npm into a temporary
    folder; the test is skipped only without node/npm or when the registry cannot be reached."""
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed: no glTF validator")
    given = os.environ.get("MAKE3D_GLTF_VALIDATOR")
    if given and _has_validator(node, given):
        return node, given
    npm = shutil.which("npm")
    if npm is None:
        pytest.skip("npm is not installed: cannot fetch the glTF validator")
    folder = tmp_path_factory.mktemp("gltf-validator")
    try:
        r = subprocess.run([npm, "install", "--silent", "--no-audit", "--no-fund", "--prefix",
                            str(folder), GLTF_VALIDATOR], capture_output=True, text=True,
                           timeout=180)
    except subprocess.TimeoutExpired:
        pytest.skip("npm install gltf-validator timed out (no registry?)")
    if r.returncode != 0 or not _has_validator(node, folder):
        pytest.skip(f"npm install {GLTF_VALIDATOR} failed: {r.stderr.strip()[-200:]}")
    return node, str(folder)


def _validate(validator, path):
    node, folder = validator
    script = ("const v=require('gltf-validator');const fs=require('fs');"
              "v.validateBytes(new Uint8Array(fs.readFileSync(process.argv[1])))"
              ".then(r=>{console.log(JSON.stringify(r.issues))},e=>{console.error(e);"
              "process.exit(2)})")
    r = subprocess.run([node, "-e", script, str(path)], cwd=folder, capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


@pytest.mark.parametrize("ext", ["glb", "gltf"])
def test_gltf_passes_the_khronos_validator(scene, tmp_path, ext, gltf_validator):
    k, lab, alpha, photo, mesh = scene
    path = write_mesh(tmp_path / f"scene.{ext}", mesh, photo)[0]
    issues = _validate(gltf_validator, path)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


def test_make3d_mesh_output_passes_the_khronos_validator(tmp_path, gltf_validator):
    """What users get: `make3d mesh` of the example photo, camera node, backdrop and all."""
    from click.testing import CliRunner

    from make3d.cli.main import cli

    photo = Path(__file__).resolve().parents[1] / "examples" / "outdoor_rocket.jpg"
    out = tmp_path / "rocket.glb"
    r = CliRunner().invoke(cli, ["-q", "mesh", str(photo), "--out", str(out)])
    assert r.exit_code == 0, r.output
    issues = _validate(gltf_validator, out)
    assert issues["numErrors"] == 0 and issues["numWarnings"] == 0, issues["messages"]


@pytest.mark.parametrize("fmt", FORMATS)
def test_point_clouds_reload_with_colours(scene, tmp_path, fmt):
    k, lab, alpha, photo, mesh = scene
    cloud = point_cloud_from_planes(lab, alpha, k, photo)
    files = write_point_cloud(tmp_path / f"points.{fmt}", cloud)
    assert len(files) == 1
    back = read_mesh(files[0])
    assert len(back.vertices) == cloud.n_points
    np.testing.assert_allclose(back.vertices, to_y_up(cloud.points), atol=2e-6)
    colours = np.asarray(back.colors)[:, :3]
    assert np.abs(colours.astype(int) - cloud.colors).max() <= 1


def test_vrml_is_make3d_style(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    files = write_mesh(tmp_path / "scene.wrl", mesh, photo)
    text = files[0].read_text()
    assert text.startswith("#VRML V2.0 utf8\n")
    for part in ("Viewpoint", "IndexedFaceSet", "TextureCoordinate", "ImageTexture",
                 '"scene_wrl_texture.jpg"', "coordIndex"):
        assert part in text
    assert files[1].name == "scene_wrl_texture.jpg" and files[1].read_bytes()[:2] == b"\xff\xd8"


def test_unknown_extension_and_empty_inputs(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    with pytest.raises(InvalidInputError, match="unknown mesh format '.stl'"):
        write_mesh(tmp_path / "scene.stl", mesh, photo)
    assert mesh_format("a/b.GLTF") == "gltf"
    empty = mesh_from_planes(np.full((48, 64), -1, np.int32), alpha, k)
    with pytest.raises(InvalidInputError, match="no faces"):
        write_mesh(tmp_path / "e.glb", empty, photo)
    assert os.listdir(tmp_path) == []


def test_float_texture_outside_unit_range_is_refused(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    for fmt in ("glb", "ply"):       # the JPEG texture and the vertex colours
        with pytest.raises(InvalidInputError, match=r"texture is a float image with values in "
                                                    r"\[200, 200\].*divide 8-bit data by 255"):
            write_mesh(tmp_path / f"scene.{fmt}", mesh, np.full((48, 64, 3), 200.0))
    with pytest.raises(InvalidInputError, match="NaN"):
        encode_texture(np.where(photo > 0.5, np.nan, photo))
    assert os.listdir(tmp_path) == []
    # a rounding error past 1 is no error, and uint8 stays accepted
    write_mesh(tmp_path / "a.glb", mesh, np.clip(photo, 0, 1) * np.float32(1.0000001))
    write_mesh(tmp_path / "b.glb", mesh, np.rint(photo * 255).astype(np.uint8))


def test_a_texture_of_another_aspect_ratio_is_refused(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    for fmt in ("glb", "obj", "ply"):
        with pytest.raises(InvalidInputError, match=r"texture is 40x96 but the mesh is of a "
                                                    r"64x48 photo"):
            write_mesh(tmp_path / f"s.{fmt}", mesh, photo[:, :40])
    assert os.listdir(tmp_path) == []
    write_mesh(tmp_path / "s.glb", mesh, photo[:, :127])     # a pixel off: the same photo
    # a strip photo: its working copy's short side is rounded (1000x29 -> 640x19)
    k = CameraIntrinsics.from_fov(640, 19, 60.0)
    strip = mesh_from_planes(np.zeros((19, 640), np.int32), [[0.0, 0.0, 0.5]], k, step=4)
    write_mesh(tmp_path / "strip.glb", strip, np.zeros((29, 1000, 3), np.uint8))


def test_unwritable_path_leaves_nothing(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    blocker = tmp_path / "file"
    blocker.write_text("x")
    with pytest.raises(FormatError, match="cannot write"):
        write_mesh(blocker / "scene.glb", mesh, photo)
    # a companion that cannot be renamed into place: the whole group is left out
    (tmp_path / "scene_obj_texture.jpg").mkdir()
    with pytest.raises(FormatError, match="scene_obj_texture.jpg"):
        write_mesh(tmp_path / "scene.obj", mesh, photo)
    assert sorted(os.listdir(tmp_path)) == ["file", "scene_obj_texture.jpg"]


def test_texture_is_shrunk_to_its_limit():
    from PIL import Image
    import io
    data = encode_texture(np.zeros((300, 500, 3), np.uint8), max_size=100)
    assert Image.open(io.BytesIO(data)).size == (100, 60)
    with pytest.raises(InvalidInputError, match="at least 16"):
        encode_texture(np.zeros((30, 50, 3), np.uint8), max_size=8)


def test_missing_trimesh_is_a_dependency_error(scene, tmp_path, monkeypatch):
    k, lab, alpha, photo, mesh = scene
    monkeypatch.setitem(sys.modules, "trimesh", None)
    with pytest.raises(DependencyNotInstalled, match="pip install"):
        write_mesh(tmp_path / "scene.glb", mesh, photo)


def _planes_file(folder, k, lab, alpha, name="scene"):
    path = folder / f"{name}.planes.npz"
    write_planes(path, labels=lab, alpha=alpha, intrinsics=k, image_shape=(96, 128))
    return path


def test_texture_for_planes_search_order(scene, tmp_path):
    k, lab, alpha, photo, mesh = scene
    d = tmp_path / "d"
    d.mkdir()
    path = _planes_file(d, k, lab, alpha)
    planes = read_planes(path)
    with pytest.raises(InvalidInputError, match="no photo to texture"):
        texture_for_planes(path, planes)
    # the depth preview: photo | gap | colour depth | bar
    prev = np.concatenate([photo, np.ones((96, 2, 3)), photo[..., ::-1], np.ones((96, 30, 3))],
                          axis=1)
    write_image(d / "scene.preview.png", prev)
    img, src = texture_for_planes(path, planes)
    assert src.endswith("scene.preview.png") and img.shape == (96, 128, 3)
    np.testing.assert_allclose(img, photo, atol=1 / 255)
    write_image(d / "scene.png", photo[::-1])
    img, src = texture_for_planes(path, planes)
    assert src.endswith("scene.png")
    np.testing.assert_allclose(img, photo[::-1], atol=1 / 255)
    other = tmp_path / "photos"
    other.mkdir()
    write_image(other / "scene.jpg", photo)
    assert texture_for_planes(path, planes, photo=other)[1].endswith("scene.jpg")
    write_image(other / "wide.png", np.zeros((40, 128, 3)))
    with pytest.raises(InvalidInputError, match="40"):
        texture_for_planes(path, planes, photo=other / "wide.png")


def test_texture_of_another_size_is_used_with_a_warning(scene, tmp_path, caplog):
    k, lab, alpha, photo, mesh = scene
    path = _planes_file(tmp_path, k, lab, alpha)
    planes = read_planes(path)
    write_image(tmp_path / "same.png", photo)
    write_image(tmp_path / "half.png", photo[::2, ::2])     # same aspect ratio, 64 x 48
    with caplog.at_level("WARNING", logger="make3d.io.meshes"):
        texture_for_planes(path, planes, photo=tmp_path / "same.png")
        assert not caplog.records
        img, _ = texture_for_planes(path, planes, photo=tmp_path / "half.png")
    assert img.shape == (48, 64, 3)
    assert len(caplog.records) == 1 and "64x48" in caplog.text and "128x96" in caplog.text


def test_the_camera_written_is_the_photos(scene, tmp_path):
    """The camera node, the extras and the VRML WorldInfo described the mesh's label grid,
    the photo's downscaled working copy (mesh-fix defect 4): with ``camera`` they give the
    photo's K and size, with the same field of view; a camera of another view is refused."""
    import re

    from make3d.core.camera import scale_intrinsics

    k, lab, alpha, photo, mesh = scene
    photo_k = scale_intrinsics(k, 640, 480)                 # the photo: 10 x the label grid
    tree = json.loads(write_mesh(tmp_path / "s.gltf", mesh, photo, camera=photo_k)[0]
                      .read_text())
    meta = tree["scenes"][0]["extras"]["make3d"]
    np.testing.assert_allclose(meta["K"], photo_k.K)
    assert (meta["width"], meta["height"]) == (640, 480)
    assert tree["cameras"][0]["perspective"]["yfov"] == pytest.approx(
        2 * np.arctan(k.height / (2 * k.fy)))
    cloud = point_cloud_from_planes(lab, alpha, k, photo)
    for path in (write_mesh(tmp_path / "s.wrl", mesh, photo, camera=photo_k)[0],
                 write_point_cloud(tmp_path / "p.wrl", cloud, camera=photo_k)[0]):
        text = path.read_text()
        assert '"size 640x480"' in text
        K = json.loads(re.search(r'"K (\[\[.*?\]\])"', text).group(1))
        np.testing.assert_allclose(K, photo_k.K)
        fov = float(re.search(r"fieldOfView ([0-9.]+)", text).group(1))
        assert fov == pytest.approx(2 * np.arctan(k.height / (2 * k.fy)), abs=1e-6)
    wide = CameraIntrinsics.from_fov(640, 480, 90.0)
    with pytest.raises(InvalidInputError, match="field of view"):
        write_mesh(tmp_path / "w.glb", mesh, photo, camera=wide)
    assert not (tmp_path / "w.glb").exists()


def test_a_16_bit_photo_textures_a_mesh_and_a_preview(tmp_path):
    """uint16 photos, which estimate_depth takes, go through to the output files too."""
    from make3d.core.camera import CameraIntrinsics
    from make3d.core.mesh import build_mesh
    from make3d.io.depthmaps import write_preview
    from make3d.io.images import read_image
    from make3d.io.meshes import write_mesh

    img16 = (np.random.default_rng(0).random((48, 64, 3)) * 65535).astype(np.uint16)
    k = CameraIntrinsics.from_fov(64, 48, 60)
    mesh = build_mesh(np.zeros((48, 64), np.int32), [[0, 0, 0.5]], k)
    write_mesh(tmp_path / "m.glb", mesh, img16)
    write_preview(tmp_path / "p.png", img16, np.full((48, 64), 2.0, np.float32))
    left = read_image(tmp_path / "p.png").image[:, :64]
    np.testing.assert_allclose(left, img16 / 65535.0, atol=1 / 255)
