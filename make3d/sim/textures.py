"""Procedural textures for the simulated worlds (numpy; nothing is downloaded).

Every generator takes a ``numpy.random.Generator`` and a size and returns an
``(S, S, 3)`` uint8 RGB image that tiles seamlessly (the noise is built on a
periodic grid), so a texture can repeat every metre or so over a large
surface.  Where scikit-image ships a real photograph of the material (brick,
grass, gravel), it is used as the detail layer, tinted and mixed with noise so
that no two worlds look alike.

:class:`TextureBank` uploads textures to one pybullet client, caching each
image by content so a world reset does not write the same file twice.
"""

import functools
import hashlib
import os
import tempfile
import zlib

import numpy as np

__all__ = ["periodic_noise", "TEXTURES", "make_texture", "facade", "pooled_texture",
           "pooled_facade", "N_VARIANTS", "TextureBank"]

#: Variants of each material kept per process by :func:`pooled_texture`.
N_VARIANTS = 8


def periodic_noise(rng, size, octaves=4, base=4, persistence=0.55):
    """Seamless fractal value noise in [0, 1].

    Parameters
    ----------
    rng : numpy.random.Generator
    size : int
        Output is ``(size, size)``.
    octaves : int
        Number of frequency doublings.
    base : int
        Cells across the image at the lowest octave.
    persistence : float
        Amplitude factor per octave.

    Returns
    -------
    ndarray of shape (size, size), float32
    """
    import cv2

    out = np.zeros((size, size), np.float32)
    amp, total = 1.0, 0.0
    for o in range(octaves):
        cells = base * 2 ** o
        if cells > size:
            break
        step = size / cells
        grid = np.pad(rng.random((cells, cells), dtype=np.float32), 2, mode="wrap")
        n = int(round(step * (cells + 4)))
        up = cv2.resize(grid, (n, n), interpolation=cv2.INTER_CUBIC)
        k = int(round(2 * step))
        out += amp * up[k:k + size, k:k + size]
        total += amp
        amp *= persistence
    out /= total
    lo, hi = out.min(), out.max()
    return ((out - lo) / max(hi - lo, 1e-9)).astype(np.float32)


def _tile(gray, size):
    """A seamless ``size`` x ``size`` tile from a grey photo (mirror tiling)."""
    g = gray.astype(np.float32) / 255.0
    h = min(g.shape[0], g.shape[1], size) // 2
    g = g[:h, :h]
    g = np.block([[g, g[:, ::-1]], [g[::-1], g[::-1, ::-1]]])
    if g.shape[0] != size:
        import cv2
        g = cv2.resize(g, (size, size), interpolation=cv2.INTER_AREA)
    return g


@functools.lru_cache(maxsize=16)
def _photo(name, size):
    import skimage.data
    tile = _tile(getattr(skimage.data, name)(), size)
    tile.setflags(write=False)
    return tile


def _colourise(level, c0, c1):
    c0, c1 = np.asarray(c0, np.float32), np.asarray(c1, np.float32)
    return level[..., None] * (c1 - c0) + c0


def _u8(rgb):
    return np.clip(np.rint(rgb * 255.0), 0, 255).astype(np.uint8)


def _jitter(rng, colour, amount=0.08):
    return np.clip(np.asarray(colour) + rng.uniform(-amount, amount, 3), 0, 1)


def _grass(rng, size):
    n = periodic_noise(rng, size, 5, 4)
    photo = _photo("grass", size)
    level = 0.55 * photo + 0.45 * n
    return _colourise(level, _jitter(rng, (0.12, 0.25, 0.06)), _jitter(rng, (0.45, 0.62, 0.22)))


def _gravel(rng, size):
    level = 0.7 * _photo("gravel", size) + 0.3 * periodic_noise(rng, size, 5, 8)
    return _colourise(level, _jitter(rng, (0.25, 0.23, 0.2)), _jitter(rng, (0.72, 0.68, 0.62)))


def _asphalt(rng, size):
    n = periodic_noise(rng, size, 6, 8, 0.7)
    fine = rng.random((size, size)).astype(np.float32)
    level = 0.6 * n + 0.4 * fine
    return _colourise(level, _jitter(rng, (0.15, 0.15, 0.16), 0.04),
                      _jitter(rng, (0.38, 0.38, 0.40), 0.05))


def _paving(rng, size):
    k = int(rng.integers(2, 5))
    r = np.arange(size)
    joint = ((r[:, None] % (size // k)) < 3) | ((r[None, :] % (size // k)) < 3)
    n = periodic_noise(rng, size, 4, 8)
    base = _colourise(n, _jitter(rng, (0.45, 0.42, 0.4)), _jitter(rng, (0.7, 0.66, 0.6)))
    base[joint] *= 0.55
    return base


def _brick(rng, size):
    level = 0.75 * _photo("brick", size) + 0.25 * periodic_noise(rng, size, 4, 8)
    return _colourise(level, _jitter(rng, (0.3, 0.1, 0.07)), _jitter(rng, (0.78, 0.45, 0.35)))


def _plaster(rng, size):
    n = periodic_noise(rng, size, 5, 4, 0.6)
    c = _jitter(rng, rng.choice([(0.85, 0.82, 0.74), (0.7, 0.72, 0.75), (0.82, 0.7, 0.55),
                                 (0.6, 0.62, 0.58)]), 0.06)
    return c[None, None, :] * (0.82 + 0.18 * n[..., None])


def _bark(rng, size):
    n = periodic_noise(rng, size, 5, 4)
    stripes = periodic_noise(np.random.default_rng(rng.integers(1 << 31)), size, 4, 16)
    level = 0.5 * n + 0.5 * np.repeat(stripes.mean(axis=0, keepdims=True), size, 0)
    return _colourise(level, _jitter(rng, (0.16, 0.11, 0.07), 0.04),
                      _jitter(rng, (0.48, 0.4, 0.3), 0.06))


def _foliage(rng, size):
    n = periodic_noise(rng, size, 6, 8, 0.75)
    spots = (rng.random((size, size)) < 0.08).astype(np.float32)
    level = np.clip(0.8 * n + 0.3 * spots, 0, 1)
    return _colourise(level, _jitter(rng, (0.04, 0.12, 0.03), 0.03),
                      _jitter(rng, (0.3, 0.55, 0.15), 0.08))


def _wood(rng, size):
    y = np.linspace(0, 1, size, endpoint=False)
    warp = periodic_noise(rng, size, 3, 2)
    rings = 0.5 + 0.5 * np.sin(2 * np.pi * (4 * y[:, None] + 0.8 * warp))
    grain = periodic_noise(rng, size, 5, 16, 0.7)
    level = 0.45 * rings + 0.55 * grain
    return _colourise(level, _jitter(rng, (0.42, 0.27, 0.15), 0.05),
                      _jitter(rng, (0.62, 0.45, 0.28), 0.05))


def _carpet(rng, size):
    n = 0.6 * periodic_noise(rng, size, 3, 4) + 0.4 * rng.random((size, size))
    c = _jitter(rng, rng.uniform(0.2, 0.7, 3), 0.0)
    return c[None, None, :] * (0.75 + 0.25 * n[..., None])


def _tiles(rng, size):
    k = int(rng.integers(3, 7))
    r = np.arange(size)
    check = ((r[:, None] // (size // k)) + (r[None, :] // (size // k))) % 2
    c0, c1 = _jitter(rng, (0.85, 0.85, 0.82)), _jitter(rng, rng.uniform(0.2, 0.8, 3), 0.0)
    img = np.where(check[..., None] == 1, c0, c1).astype(np.float32)
    img *= 0.9 + 0.1 * periodic_noise(rng, size, 4, 8)[..., None]
    return img


#: name -> generator(rng, size) -> float RGB in [0, 1].
TEXTURES = {
    "grass": _grass, "gravel": _gravel, "asphalt": _asphalt, "paving": _paving,
    "brick": _brick, "plaster": _plaster, "bark": _bark, "foliage": _foliage,
    "wood": _wood, "carpet": _carpet, "tiles": _tiles,
}


def make_texture(name, rng, size=128):
    """A tileable texture.

    Parameters
    ----------
    name : str
        One of :data:`TEXTURES`.
    rng : numpy.random.Generator
    size : int

    Returns
    -------
    ndarray of shape (size, size, 3), uint8

    Examples
    --------
    >>> import numpy as np
    >>> make_texture("asphalt", np.random.default_rng(0), 32).shape
    (32, 32, 3)
    """
    return _u8(TEXTURES[name](rng, size))


def facade(rng, floors, bays, size=256, wall=None):
    """A building face with ``floors`` x ``bays`` windows, mapped once per face.

    Parameters
    ----------
    rng : numpy.random.Generator
    floors, bays : int
        Window rows and columns.
    size : int
    wall : {"brick", "plaster"}, optional
        Wall material; random if None.

    Returns
    -------
    ndarray of shape (size, size, 3), uint8
    """
    wall = wall or ("brick" if rng.random() < 0.4 else "plaster")
    img = TEXTURES[wall](rng, size).astype(np.float32)
    glass = _jitter(rng, rng.choice([(0.2, 0.25, 0.3), (0.45, 0.55, 0.65), (0.12, 0.12, 0.14)]), 0.05)
    frame = _jitter(rng, (0.9, 0.9, 0.88), 0.1)
    fy, fx = size / floors, size / bays
    wy, wx = rng.uniform(0.4, 0.65) * fy, rng.uniform(0.35, 0.6) * fx
    r = np.arange(size)
    ry = (r % fy) - (fy - wy) / 2
    rx = (r % fx) - (fx - wx) / 2
    inside = ((ry >= 0) & (ry < wy))[:, None] & ((rx >= 0) & (rx < wx))[None, :]
    border = (((ry >= -2) & (ry < wy + 2))[:, None] & ((rx >= -2) & (rx < wx + 2))[None, :]) & ~inside
    shade = 0.85 + 0.3 * periodic_noise(rng, size, 3, 4)[..., None]
    img[border] = frame
    img = np.where(inside[..., None], glass[None, None, :] * shade, img)
    return _u8(img)


def _variant_rng(*key):
    return np.random.default_rng([zlib.crc32(repr(key).encode())])


@functools.lru_cache(maxsize=256)
def pooled_texture(name, variant, size=128):
    """Variant ``variant`` of a material, made once per process (read-only).

    The worlds draw a variant number from their seeded generator, so a
    scene is as reproducible as with :func:`make_texture`, without paying
    for the texture synthesis at every reset.

    Parameters
    ----------
    name : str
        One of :data:`TEXTURES`.
    variant : int
        0 .. :data:`N_VARIANTS` - 1 (any integer works).
    size : int

    Returns
    -------
    ndarray of shape (size, size, 3), uint8
    """
    img = make_texture(name, _variant_rng(name, int(variant), size), size)
    img.setflags(write=False)
    return img


@functools.lru_cache(maxsize=512)
def pooled_facade(floors, bays, variant, size=256):
    """Variant ``variant`` of a facade with ``floors`` x ``bays`` windows (see :func:`facade`).

    Made once per process and argument set, as :func:`pooled_texture`.

    Parameters
    ----------
    floors, bays : int
        Window rows and columns.
    variant : int
        Variant number (any integer).
    size : int
        Side of the image, pixels.

    Returns
    -------
    ndarray of shape (size, size, 3), uint8
        Read-only (shared between calls).
    """
    img = facade(_variant_rng("facade", int(floors), int(bays), int(variant), size),
                 int(floors), int(bays), size)
    img.setflags(write=False)
    return img


class TextureBank:
    """Textures uploaded to one pybullet client (as BMP files), cached by content.

    Parameters
    ----------
    client : int
        pybullet ``physicsClientId``.
    folder : str, optional
        Where the PNG files go (a private temporary folder by default,
        removed by :meth:`close`).
    """

    def __init__(self, client, folder=None):
        self.client = client
        self._own = folder is None
        self.folder = folder or tempfile.mkdtemp(prefix="make3d-tex-")
        self._ids = {}

    def upload(self, image):
        """pybullet texture id of an ``(S, S, 3)`` uint8 image.

        Parameters
        ----------
        image : ndarray of shape (S, S, 3), uint8

        Returns
        -------
        int
        """
        from PIL import Image

        from make3d.sim.camera import import_pybullet

        key = hashlib.sha1(np.ascontiguousarray(image).tobytes()
                           + str(image.shape).encode()).hexdigest()
        if key not in self._ids:
            path = os.path.join(self.folder, f"{key}.bmp")  # no compression: fast to write
            if not os.path.exists(path):
                Image.fromarray(image, "RGB").save(path, format="BMP")
            p = import_pybullet()
            self._ids[key] = p.loadTexture(path, physicsClientId=self.client)
        return self._ids[key]

    def forget(self):
        """Forget uploaded ids (after ``resetSimulation`` they are gone)."""
        self._ids.clear()

    def close(self):
        """Remove the private texture folder."""
        self._ids.clear()
        if self._own and self.folder and os.path.isdir(self.folder):
            for name in os.listdir(self.folder):
                try:
                    os.remove(os.path.join(self.folder, name))
                except OSError:  # pragma: no cover - already gone
                    pass
            try:
                os.rmdir(self.folder)
            except OSError:  # pragma: no cover
                pass
        self.folder = None
