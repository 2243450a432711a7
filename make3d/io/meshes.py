"""Mesh and point-cloud files: glTF (.glb/.gltf), OBJ (+.mtl + texture), PLY and VRML 2.0 (.wrl).

The format comes from the file extension (:data:`MESH_FORMATS`).  Files are
in metres with +Y up, as glTF expects: the photo's camera sits at the origin
looking down -Z (x right, y up), i.e. :func:`make3d.core.mesh.to_y_up` of the
OpenCV camera frame.  What each format holds:

=========  ================================================================
``.glb``   one binary glTF file: mesh, UVs, the photo as an embedded JPEG
           texture (material ``KHR_materials_unlit``: the photo shows as it
           is, not re-lit), and the camera as a perspective camera node at
           the origin; ``scenes[0].extras.make3d`` keeps ``K``, the image size
           and the frame.
``.gltf``  the same as JSON with the buffers (and the texture) embedded as
           data URIs: still a single file.
``.obj``   Wavefront OBJ with ``vt`` texture coordinates, plus ``NAME.mtl``
           and the texture ``NAME_obj_texture.jpg`` beside it.
``.ply``   binary PLY with a colour per vertex (sampled from the photo).
``.wrl``   VRML 2.0 as Make3D wrote it: a ``Viewpoint`` at the camera and an
           ``IndexedFaceSet`` with ``TextureCoordinate`` and an
           ``ImageTexture`` naming ``NAME_wrl_texture.jpg`` beside it.
=========  ================================================================

Each format's companion files carry the format in their name, so
``scene.obj`` and ``scene.wrl`` in one folder never share (or overwrite, or
remove) each other's texture.

The camera every format describes (glTF's camera node and
``scenes[0].extras.make3d``, VRML's ``Viewpoint`` and ``WorldInfo``) is
the one given to :func:`write_mesh` / :func:`write_point_cloud` as
``camera``: ``make3d mesh`` passes the photo's own (its size and focal
length in the photo's pixels, as ``make3d depth`` reports them), not that of
the downscaled working copy the planes were found on (the mesh's
``intrinsics``); both have the same field of view.

Point clouds (:func:`write_point_cloud`) go to the same extensions: glTF
``POINTS`` with ``COLOR_0``, OBJ ``v x y z r g b`` lines, PLY vertices with
colours, VRML ``PointSet`` with ``Color``.

glTF, OBJ and PLY are written through trimesh; VRML by this module (trimesh
has no VRML exporter), which also reads it back (:func:`read_mesh`).  Every
file of one output (e.g. ``.obj``, ``.mtl``, texture) is written to a
temporary name and renamed into place only when all of them are complete
(:mod:`make3d.io.atomic`), so a failure leaves no partial output.
"""

import contextlib
import io
import json
import logging
import math
from pathlib import Path
import re
import struct

import numpy as np

import make3d
from make3d.core._checks import to_uint8
from make3d.core.camera import CameraIntrinsics, same_aspect
from make3d.core.mesh import PointCloud, SceneMesh, sample_colors, to_y_up
from make3d.errors import DependencyNotInstalled, FormatError, InvalidInputError
from make3d.io.atomic import atomic_write

__all__ = ["MESH_FORMATS", "mesh_format", "output_files", "write_mesh", "write_point_cloud",
           "read_mesh", "encode_texture", "texture_for_planes", "planes_stem",
           "PHOTO_SUFFIXES", "TEXTURE_SIZE", "TEXTURE_QUALITY"]

log = logging.getLogger(__name__)

#: Extension -> format name.
MESH_FORMATS = {".glb": "glb", ".gltf": "gltf", ".obj": "obj", ".ply": "ply", ".wrl": "wrl"}
#: Default longest side of the texture, pixels (a 12 MP photo is shrunk to this).
TEXTURE_SIZE = 4096
#: JPEG quality of the texture.
TEXTURE_QUALITY = 90
#: Companion files per format, as suffixes appended to the output's stem.
_COMPANIONS = {"obj": (".mtl", "_obj_texture.jpg"), "wrl": ("_wrl_texture.jpg",)}
_FRAME = ("metres; +Y up: x right, y up, the photo's camera at the origin looking down -Z "
          "(OpenCV camera frame rotated 180 degrees about x)")


def _trimesh():
    try:
        import trimesh
    except ImportError as exc:
        raise DependencyNotInstalled('writing meshes needs trimesh; run: pip install '
                                     '"trimesh>=4"') from exc
    return trimesh


def mesh_format(path):
    """Format name of a mesh file from its extension.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    str
        One of ``"glb"``, ``"gltf"``, ``"obj"``, ``"ply"``, ``"wrl"``.

    Raises
    ------
    InvalidInputError
        For any other extension.

    Examples
    --------
    >>> from make3d.io.meshes import mesh_format
    >>> mesh_format("scene.GLB")
    'glb'
    """
    ext = Path(path).suffix.lower()
    if ext not in MESH_FORMATS:
        raise InvalidInputError(f"unknown mesh format {Path(path).suffix or '(none)'!r} of "
                                f"{path}; use one of {', '.join(MESH_FORMATS)}")
    return MESH_FORMATS[ext]


def output_files(path, *, point_cloud=False):
    """Every file that writing ``path`` creates: the file itself, then its companions.

    A companion's name holds the format (``NAME_obj_texture.jpg``,
    ``NAME_wrl_texture.jpg``), so outputs of different formats never share one.

    Parameters
    ----------
    path : str or Path
        The mesh file; its extension gives the format (:data:`MESH_FORMATS`).
    point_cloud : bool, optional
        A point cloud is written without companions (no material or texture).

    Returns
    -------
    list of Path
        ``path`` first, then its companions, beside it.

    Raises
    ------
    InvalidInputError
        If the extension is not a known mesh format.

    Examples
    --------
    >>> from make3d.io.meshes import output_files
    >>> [p.name for p in output_files("out/scene.obj")]
    ['scene.obj', 'scene.mtl', 'scene_obj_texture.jpg']
    >>> [p.name for p in output_files("out/scene.wrl")]
    ['scene.wrl', 'scene_wrl_texture.jpg']
    >>> [p.name for p in output_files("out/scene.obj", point_cloud=True)]
    ['scene.obj']
    """
    path = Path(path)
    fmt = mesh_format(path)
    if point_cloud:
        return [path]
    return [path] + [path.with_name(path.stem + s) for s in _COMPANIONS.get(fmt, ())]


def _to_u8(image):
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InvalidInputError(f"texture must be an (H, W, 3) RGB image, got {img.shape=}")
    return to_uint8(img, "texture")


def encode_texture(image, max_size=TEXTURE_SIZE, quality=TEXTURE_QUALITY):
    """JPEG bytes of the texture, shrunk so its longest side is at most ``max_size``.

    Parameters
    ----------
    image : ndarray of shape (H, W, 3)
        uint8, uint16 or float in [0, 1], RGB.
    max_size : int
    quality : int
        JPEG quality 1..100.

    Returns
    -------
    bytes

    Raises
    ------
    InvalidInputError
        If the image is not (H, W, 3) uint8 or float in [0, 1],
        ``max_size`` is below 16 or ``quality`` is not 1..100.
    """
    import cv2
    from PIL import Image

    img = _to_u8(image)
    if not max_size >= 16:
        raise InvalidInputError(f"texture size must be at least 16 pixels, got {max_size}")
    if isinstance(quality, bool) or not isinstance(quality, (int, np.integer)) \
            or not 1 <= quality <= 100:
        raise InvalidInputError(f"JPEG quality must be a whole number 1..100, got {quality!r}")
    H, W = img.shape[:2]
    if max(H, W) > max_size:
        s = max_size / max(H, W)
        img = cv2.resize(img, (max(1, round(W * s)), max(1, round(H * s))),
                         interpolation=cv2.INTER_AREA)
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality))
    return buf.getvalue()


def _write_files(files):
    """Write {path: bytes} atomically as a group: all renamed only once all are written.

    The first file is renamed last, so the main file appears only after its
    companions.
    """
    for path in files:
        if Path(path).is_dir():
            raise FormatError(f"cannot write {path}: a folder of that name is in the way")
    existed = {path: Path(path).exists() for path in files}
    current = None
    try:
        with contextlib.ExitStack() as stack:
            for current, data in files.items():
                fh = stack.enter_context(atomic_write(current))
                fh.write(data)
    except BaseException as exc:
        # a rename into place failed after others succeeded: take the new files away again
        for path, was in existed.items():
            if not was:
                with contextlib.suppress(OSError):
                    Path(path).unlink()
        if isinstance(exc, OSError) and not isinstance(exc, FormatError):
            raise FormatError(f"cannot write {exc.filename or current}: "
                              f"{exc.strerror or exc}") from None
        raise
    return list(files)


def _check_mesh(mesh):
    if not isinstance(mesh, SceneMesh):
        raise InvalidInputError(f"mesh must be a SceneMesh, got {type(mesh).__name__}")
    if mesh.n_faces == 0:
        raise InvalidInputError("the mesh has no faces: nothing to write")


def _camera(camera, intr):
    """The camera to describe in the file: ``camera``, or the model's ``intr`` if None.

    ``camera`` must have the field of view of ``intr`` (e.g. the photo, of
    which ``intr`` is a resized working copy), within 1%.
    """
    if camera is None:
        return intr
    if not isinstance(camera, CameraIntrinsics):
        raise InvalidInputError(f"camera must be a CameraIntrinsics, got "
                                f"{type(camera).__name__}")
    for a, b, what in ((camera.width / camera.fx, intr.width / intr.fx, "horizontal"),
                       (camera.height / camera.fy, intr.height / intr.fy, "vertical")):
        if abs(a - b) > 0.01 * b:
            raise InvalidInputError(f"camera has another {what} field of view than the "
                                    f"model's ({camera} against {intr}); give the camera of "
                                    f"the photo the model was made from")
    return camera


def _camera_meta(intr):
    return {"K": intr.K.tolist(), "width": intr.width, "height": intr.height,
            "frame": _FRAME, "make3d_version": make3d.__version__}


def _trimesh_mesh(mesh, texture_jpeg, name):
    """A trimesh.Trimesh in the +Y-up frame, textured with the JPEG bytes."""
    trimesh = _trimesh()
    from PIL import Image
    from trimesh.visual import TextureVisuals
    from trimesh.visual.material import PBRMaterial

    img = Image.open(io.BytesIO(texture_jpeg))  # format JPEG: trimesh embeds it as JPEG
    mat = PBRMaterial(name=name, baseColorTexture=img, baseColorFactor=[255, 255, 255, 255],
                      metallicFactor=0.0, roughnessFactor=1.0, doubleSided=True)
    return trimesh.Trimesh(vertices=to_y_up(mesh.vertices), faces=mesh.faces,
                           visual=TextureVisuals(uv=mesh.uv, material=mat), process=False)


def _scene(geometry, intr):
    trimesh = _trimesh()
    from trimesh.scene.cameras import Camera

    scene = trimesh.Scene()
    scene.add_geometry(geometry, node_name="model", geom_name="model")
    scene.camera = Camera(name="camera", resolution=(intr.width, intr.height),
                          focal=(intr.fx, intr.fy), z_near=0.05)
    # the photo's camera: at the origin, looking down -Z with +Y up (glTF's own convention)
    scene.graph.update(frame_to="camera", frame_from=scene.graph.base_frame, matrix=np.eye(4))
    return scene


def _glb_split(data):
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    if magic != b"glTF" or version != 2 or length != len(data):
        raise FormatError("not a GLB 2.0 file")
    jlen, jtype = struct.unpack_from("<I4s", data, 12)
    if jtype != b"JSON":
        raise FormatError("GLB without a JSON chunk first")
    tree = json.loads(data[20:20 + jlen])
    rest = data[20 + jlen:]
    return tree, rest


def _glb_join(tree, rest):
    j = json.dumps(tree, separators=(",", ":")).encode("utf-8")
    j += b" " * ((-len(j)) % 4)
    body = struct.pack("<I4s", len(j), b"JSON") + j + rest
    return struct.pack("<4sII", b"glTF", 2, 12 + len(body)) + body


def _patch_gltf(tree, intr, unlit=True):
    """make3d's additions to trimesh's glTF JSON (in place)."""
    tree.setdefault("asset", {})["generator"] = f"make3d {make3d.__version__} (trimesh)"
    tree["scenes"][0].setdefault("extras", {})["make3d"] = _camera_meta(intr)
    if unlit and tree.get("materials"):
        for m in tree["materials"]:
            m.setdefault("extensions", {})["KHR_materials_unlit"] = {}
        used = tree.setdefault("extensionsUsed", [])
        if "KHR_materials_unlit" not in used:
            used.append("KHR_materials_unlit")
    for node in tree.get("nodes", []):
        if "camera" in node:
            node["name"] = "camera"
    # glTF's aspectRatio is the viewport's width / height (trimesh writes the ratio of
    # the field-of-view angles instead); yfov is the full vertical angle
    for cam in tree.get("cameras", []):
        if cam.get("type") == "perspective":
            cam["perspective"]["aspectRatio"] = intr.width * intr.fy / (intr.height * intr.fx)
            cam["perspective"]["yfov"] = 2 * math.atan(intr.height / (2 * intr.fy))
    # bufferView targets (the validator hints at them; GPUs upload by them)
    views = tree.get("bufferViews", [])
    acc = tree.get("accessors", [])
    for mesh in tree.get("meshes", []):
        for prim in mesh.get("primitives", []):
            pairs = [(a, 34962) for a in prim.get("attributes", {}).values()]
            if "indices" in prim:
                pairs.append((prim["indices"], 34963))
            for a, target in pairs:
                bv = acc[a].get("bufferView") if a < len(acc) else None
                if bv is not None and bv < len(views):
                    views[bv]["target"] = target
    return tree


def _gltf_bytes(scene, fmt, intr, unlit=True):
    trimesh = _trimesh()
    if fmt == "glb":
        data = trimesh.exchange.gltf.export_glb(scene, include_normals=False)
        tree, rest = _glb_split(data)
        return _glb_join(_patch_gltf(tree, intr, unlit), rest)
    files = trimesh.exchange.gltf.export_gltf(scene, include_normals=False, embed_buffers=True)
    tree = json.loads(files["model.gltf"])
    return json.dumps(_patch_gltf(tree, intr, unlit), separators=(",", ":")).encode("utf-8")


def _vrml_header(intr, title):
    # VRML's fieldOfView is the smaller of the horizontal and vertical angles
    fov = 2 * math.atan(min(intr.width / (2 * intr.fx), intr.height / (2 * intr.fy)))
    return (f"#VRML V2.0 utf8\n"
            f"# make3d {make3d.__version__}: {_FRAME}\n"
            f"WorldInfo {{ title {json.dumps(title)} info [ \"K {intr.K.tolist()}\" "
            f"\"size {intr.width}x{intr.height}\" ] }}\n"
            f"NavigationInfo {{ type [ \"EXAMINE\" \"ANY\" ] headlight TRUE }}\n"
            f"Viewpoint {{ position 0 0 0 orientation 0 0 1 0 fieldOfView {fov:.6f} "
            f"description \"photo camera\" }}\n")


def _rows(arr, fmt):
    """Text rows ``fmt`` per row of ``arr`` (fast: one %-format of the whole array)."""
    arr = np.asarray(arr)
    if len(arr) == 0:
        return ""
    return (fmt * len(arr)) % tuple(arr.ravel().tolist())


def _vrml_mesh(mesh, texture_name, title, camera):
    v = to_y_up(mesh.vertices)
    return (_vrml_header(camera, title)
            + "Shape {\n appearance Appearance {\n  texture ImageTexture { url [ "
            + json.dumps(texture_name) + " ] repeatS FALSE repeatT FALSE }\n }\n"
            + " geometry IndexedFaceSet {\n  solid FALSE\n  ccw TRUE\n"
            + "  coord Coordinate { point [\n" + _rows(v, "%.6f %.6f %.6f,\n") + "  ] }\n"
            + "  texCoord TextureCoordinate { point [\n" + _rows(mesh.uv, "%.6f %.6f,\n")
            + "  ] }\n  coordIndex [\n" + _rows(mesh.faces, "%d %d %d -1,\n") + "  ]\n"
            + " }\n}\n").encode("utf-8")


def _vrml_points(cloud, title, camera):
    v = to_y_up(cloud.points)
    return (_vrml_header(camera, title)
            + "Shape {\n geometry PointSet {\n  coord Coordinate { point [\n"
            + _rows(v, "%.6f %.6f %.6f,\n") + "  ] }\n  color Color { color [\n"
            + _rows(cloud.colors / 255.0, "%.4f %.4f %.4f,\n") + "  ] }\n }\n}\n"
            ).encode("utf-8")


def _mtl(name, texture_name):
    return (f"# make3d {make3d.__version__}\nnewmtl {name}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\n"
            f"d 1\nillum 1\nmap_Kd {texture_name}\n").encode("utf-8")


def write_mesh(path, mesh, texture, *, texture_size=TEXTURE_SIZE, quality=TEXTURE_QUALITY,
               unlit=True, camera=None):
    """Write a textured mesh; the format comes from the extension (see the module notes).

    Parameters
    ----------
    path : str or os.PathLike
        ``.glb``, ``.gltf``, ``.obj``, ``.ply`` or ``.wrl``.
    mesh : SceneMesh
        In the OpenCV camera frame (converted to +Y up here).
    texture : ndarray of shape (H, W, 3)
        The photo, uint8, uint16 or float in [0, 1] (any resolution with the mesh's
        field of view).
    texture_size : int, optional
        Longest side of the stored texture, pixels.
    quality : int, optional
        JPEG quality of the texture.
    unlit : bool, optional
        glTF: mark the material ``KHR_materials_unlit``.
    camera : CameraIntrinsics, optional
        The camera the file describes (glTF camera node and extras, VRML
        Viewpoint): the photo's, in its pixels.  Default: the mesh's
        ``intrinsics`` (its label grid's).  Same field of view as those.

    Returns
    -------
    list of Path
        The files written (:func:`output_files`).

    Raises
    ------
    InvalidInputError
        For an unknown extension, an empty mesh, a texture that is not
        (H, W, 3) uint8 or float in [0, 1] or not of the mesh's photo's aspect
        ratio (its UVs would stretch it), or a ``camera`` of another field of
        view.
    FormatError
        If a file cannot be written (nothing is left behind).
    DependencyNotInstalled
        If trimesh is missing.

    Examples
    --------
    >>> import tempfile
    >>> import numpy as np
    >>> from make3d.core.camera import CameraIntrinsics
    >>> from make3d.core.mesh import mesh_from_planes
    >>> from make3d.io.meshes import read_mesh, write_mesh
    >>> k = CameraIntrinsics.from_fov(32, 24, 60.0)
    >>> mesh = mesh_from_planes(np.zeros((24, 32), np.int32), [[0, 0, 0.5]], k)
    >>> with tempfile.TemporaryDirectory() as tmp:
    ...     files = write_mesh(f"{tmp}/scene.obj", mesh, np.ones((24, 32, 3)))
    ...     [f.name for f in files], len(read_mesh(files[0]).vertices) == mesh.n_vertices
    (['scene.obj', 'scene.mtl', 'scene_obj_texture.jpg'], True)
    """
    paths = output_files(path)
    fmt = mesh_format(path)
    _check_mesh(mesh)
    camera = _camera(camera, mesh.intrinsics)
    _check_texture_aspect(texture, mesh.intrinsics)
    name = re.sub(r"\s+", "_", Path(path).stem) or "model"
    if fmt == "ply":
        trimesh = _trimesh()
        tm = trimesh.Trimesh(vertices=to_y_up(mesh.vertices), faces=mesh.faces,
                             vertex_colors=sample_colors(_to_u8(texture), mesh.uv),
                             process=False)
        data = trimesh.exchange.ply.export_ply(tm, encoding="binary", include_attributes=False)
        return _write_files({paths[0]: data})
    jpeg = encode_texture(texture, texture_size, quality)
    if fmt in ("glb", "gltf"):
        scene = _scene(_trimesh_mesh(mesh, jpeg, name), camera)
        return _write_files({paths[0]: _gltf_bytes(scene, fmt, camera, unlit)})
    if fmt == "obj":
        trimesh = _trimesh()
        tm = _trimesh_mesh(mesh, jpeg, name)
        text, _ = trimesh.exchange.obj.export_obj(
            tm, include_normals=False, include_color=False, include_texture=True,
            return_texture=True, mtl_name=paths[1].name, digits=6,
            header=f"make3d {make3d.__version__}: {_FRAME}")
        return _write_files({paths[0]: text.encode("utf-8"),
                             paths[1]: _mtl(name, paths[2].name), paths[2]: jpeg})
    # wrl
    return _write_files({paths[0]: _vrml_mesh(mesh, paths[1].name, name, camera),
                         paths[1]: jpeg})


def write_point_cloud(path, cloud, *, camera=None):
    """Write a coloured point cloud; the format comes from the extension.

    Parameters
    ----------
    path : str or os.PathLike
        ``.glb``, ``.gltf``, ``.obj``, ``.ply`` or ``.wrl``.
    cloud : PointCloud
        In the OpenCV camera frame (converted to +Y up here).
    camera : CameraIntrinsics, optional
        As in :func:`write_mesh` (default: the cloud's ``intrinsics``).

    Returns
    -------
    list of Path

    Raises
    ------
    InvalidInputError
        For an unknown extension, an empty cloud, or a ``camera`` of another
        field of view.
    FormatError
        If the file cannot be written.
    DependencyNotInstalled
        If trimesh is missing.
    """
    fmt = mesh_format(path)
    if not isinstance(cloud, PointCloud):
        raise InvalidInputError(f"cloud must be a PointCloud, got {type(cloud).__name__}")
    if cloud.n_points == 0:
        raise InvalidInputError("the point cloud is empty: nothing to write")
    camera = _camera(camera, cloud.intrinsics)
    path = Path(path)
    if fmt == "wrl":
        return _write_files({path: _vrml_points(cloud, path.stem, camera)})
    trimesh = _trimesh()
    rgba = np.concatenate([cloud.colors, np.full((cloud.n_points, 1), 255, np.uint8)], axis=1)
    pc = trimesh.PointCloud(to_y_up(cloud.points), colors=rgba)
    if fmt in ("glb", "gltf"):
        data = _gltf_bytes(_scene(pc, camera), fmt, camera, unlit=False)
    elif fmt == "ply":
        data = trimesh.exchange.ply.export_ply(pc, encoding="binary")
    else:
        data = trimesh.exchange.obj.export_obj(
            pc, include_color=True, digits=6,
            header=f"make3d {make3d.__version__}: {_FRAME}").encode("utf-8")
    return _write_files({path: data})


# --------------------------------------------------------------------------- textures

#: Photo extensions looked for beside a plane file, in this order.
PHOTO_SUFFIXES = (".jpg", ".jpeg", ".png", ".tif", ".tiff", ".webp")
_PLANES_SUFFIX = ".planes.npz"


def planes_stem(path):
    """``NAME`` of ``NAME.planes.npz`` (or of ``NAME.npz``).

    Parameters
    ----------
    path : str or Path
        A plane file (``.planes.npz`` matched in any case).

    Returns
    -------
    str
        The file name without ``.planes.npz``, or else without its last
        suffix.

    Examples
    --------
    >>> from make3d.io.meshes import planes_stem
    >>> planes_stem("d/photo.planes.npz")
    'photo'
    """
    name = Path(path).name
    if name.lower().endswith(_PLANES_SUFFIX):
        return name[:-len(_PLANES_SUFFIX)]
    return Path(path).stem


def _photo_in(folder, stem):
    for suffix in PHOTO_SUFFIXES:
        for s in (suffix, suffix.upper()):
            cand = Path(folder) / (stem + s)
            if cand.is_file():
                return cand
    return None


def _check_texture_aspect(texture, intr):
    """The UVs span the photo: a texture of another aspect ratio would be stretched."""
    t = np.asarray(texture)
    if t.ndim < 2 or min(t.shape[:2]) < 1:
        return              # the texture checks that follow say what is wrong
    H, W = t.shape[:2]
    if not same_aspect(W, H, intr.width, intr.height):
        raise InvalidInputError(f"the texture is {W}x{H} but the mesh is of a "
                                f"{intr.width}x{intr.height} photo (another aspect ratio: it "
                                f"would be stretched); texture it with that photo")


def _check_aspect(image, image_shape, source):
    H, W = image.shape[:2]
    h, w = int(image_shape[0]), int(image_shape[1])
    if not same_aspect(W, H, w, h):
        raise InvalidInputError(f"the texture {source} is {W}x{H} but the planes are of a "
                                f"{w}x{h} photo; pass the photo they were made from with "
                                f"--photo")
    if (W, H) != (w, h) and not str(source).endswith(":image"):
        # the same aspect ratio: a resized copy of the photo, or another photo; say so
        log.warning("%s is %dx%d but the planes were made from a %dx%d photo; texturing with "
                    "it (same aspect ratio): check it is the same photo", source, W, H, w, h)
    return image


def texture_for_planes(path, planes, photo=None):
    """Find the photo to texture a plane file with.

    Looked for in this order: ``photo`` (a photo file, or a folder holding
    ``NAME.jpg`` / ``.jpeg`` / ``.png`` / ``.tif`` / ``.tiff`` / ``.webp``);
    an ``image`` array stored in the plane file; ``meta["source"]`` if the
    plane file names its photo; ``NAME.<photo suffix>`` beside the plane
    file; and last the photo half of ``NAME.preview.png`` written by
    ``make3d depth`` beside it (at most 1200 x 900 pixels).

    Parameters
    ----------
    path : str or os.PathLike
        The plane file (``NAME.planes.npz``).
    planes : make3d.io.depthmaps.Planes
        Read from ``path``.
    photo : str or os.PathLike, optional

    Returns
    -------
    image : ndarray of shape (H, W, 3)
        float32 in [0, 1] or uint8.
    source : str
        Where it came from.

    Raises
    ------
    InvalidInputError
        If none is found, or the photo's aspect ratio is not the planes'.
    FormatError
        If the photo cannot be read.
    """
    from make3d.io.images import read_image

    path = Path(path)
    stem = planes_stem(path)
    shape = planes.image_shape
    if photo is not None:
        p = Path(photo)
        if p.is_dir():
            found = _photo_in(p, stem)
            if found is None:
                raise InvalidInputError(f"no photo {stem}.jpg (or .jpeg/.png/.tif/.webp) in "
                                        f"{p} to texture {path} with")
            p = found
        return _check_aspect(read_image(p).image, shape, p), str(p)
    img = planes.extra.get("image")
    if img is not None and img.ndim == 3 and img.shape[2] == 3:
        return _check_aspect(img, shape, f"{path}:image"), f"{path}:image"
    src = planes.meta.get("source")
    if isinstance(src, str):
        p = Path(src) if Path(src).is_absolute() else path.parent / src
        if p.is_file():
            return _check_aspect(read_image(p).image, shape, p), str(p)
    found = _photo_in(path.parent, stem)
    if found is not None:
        return _check_aspect(read_image(found).image, shape, found), str(found)
    preview = path.parent / f"{stem}.preview.png"
    if preview.is_file():
        img = _photo_from_preview(preview, shape)
        if img is not None:
            return img, str(preview)
    raise InvalidInputError(f"no photo to texture {path} with: pass --photo PHOTO (or a "
                            f"folder holding {stem}.jpg), or put {stem}.jpg (or .png, .tif, "
                            f".webp) beside it")


def _photo_from_preview(preview, image_shape):
    """The photo part of a ``make3d depth`` preview (photo | gap | depth | colour bar)."""
    from make3d.core.imageops import fit_size
    from make3d.core.model import MIN_WORK_SIDE
    from make3d.errors import Make3DError
    from make3d.io.images import read_image

    H, W = int(image_shape[0]), int(image_shape[1])
    w, h = fit_size(W, H, 1200, 900, min_short=MIN_WORK_SIDE)    # as fit_preview
    try:
        img = read_image(preview).image
    except Make3DError as exc:      # e.g. the 8-row preview of a strip from an older version
        log.info("%s not used as the photo: %s", preview, exc)
        return None
    if img.shape[0] != h or img.shape[1] < 2 * w:
        log.info("%s does not have the layout of a make3d depth preview; not used", preview)
        return None
    return np.ascontiguousarray(img[:, :w])


# --------------------------------------------------------------------------- reading

def _floats(block):
    return np.array(block.replace(",", " ").split(), dtype=np.float64)


def _read_vrml(path):
    trimesh = _trimesh()
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"cannot read {path}: {exc}") from None
    if not text.startswith("#VRML V2.0"):
        raise FormatError(f"{path} is not a VRML 2.0 file (no '#VRML V2.0' header)")

    def block(name):
        m = re.search(name + r"\s*\{\s*(?:point|color)\s*\[([^\]]*)\]", text)
        return None if m is None else _floats(m.group(1))

    coord = block("Coordinate")
    if coord is None or coord.size % 3:
        raise FormatError(f"{path} has no Coordinate point list that make3d can read")
    verts = coord.reshape(-1, 3)
    m = re.search(r"coordIndex\s*\[([^\]]*)\]", text)
    if m is None:  # a PointSet
        col = block("Color")
        colors = None
        if col is not None and col.size == verts.size:
            colors = np.round(col.reshape(-1, 3) * 255).astype(np.uint8)
        return trimesh.PointCloud(verts, colors=colors)
    idx = np.array(m.group(1).replace(",", " ").split(), dtype=np.int64)
    if idx.size % 4 or (idx.size and not (idx[3::4] == -1).all()):
        raise FormatError(f"{path}: make3d reads triangle IndexedFaceSets only")
    faces = idx.reshape(-1, 4)[:, :3]
    tc = block("TextureCoordinate")
    url = re.search(r"ImageTexture\s*\{\s*url\s*\[?\s*\"([^\"]+)\"", text)
    visual = None
    if tc is not None and url is not None:
        from PIL import Image
        from trimesh.visual import TextureVisuals

        img_path = Path(path).parent / url.group(1)
        try:
            with Image.open(img_path) as im:
                img = im.copy()
        except OSError as exc:
            raise FormatError(f"{path}: cannot read its texture {img_path}: {exc}") from None
        visual = TextureVisuals(uv=tc.reshape(-1, 2), image=img)
    return trimesh.Trimesh(verts, faces, visual=visual, process=False)


def read_mesh(path):
    """Read a mesh or point cloud back (any of :data:`MESH_FORMATS`).

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    trimesh.Trimesh or trimesh.PointCloud
        In the file's frame (+Y up for make3d's files), vertices in file
        order (nothing merged); a glTF scene's single geometry is returned
        by itself.

    Raises
    ------
    FormatError
        If the file is missing or unreadable.
    InvalidInputError
        For an unknown extension.
    """
    fmt = mesh_format(path)
    if not Path(path).is_file():
        raise FormatError(f"{path}: no such file; check the path")
    if fmt == "wrl":
        return _read_vrml(path)
    trimesh = _trimesh()
    try:
        loaded = trimesh.load(str(path), process=False, maintain_order=True)
    except Exception as exc:  # trimesh raises many kinds on bad files
        raise FormatError(f"cannot read {path} as {fmt}: {exc}") from None
    if isinstance(loaded, trimesh.Scene):
        geoms = list(loaded.geometry.values())
        if len(geoms) != 1:
            raise FormatError(f"{path} holds {len(geoms)} geometries; make3d writes one")
        return geoms[0]
    return loaded
