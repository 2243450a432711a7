import numpy as np
import pytest
from click.testing import CliRunner


@pytest.fixture
def runner():
    return CliRunner()


def synthetic_photo(width=192, height=144, seed=2376609660):
    """A small RGB photo-like image: textured ground below a smooth sky, a box in front."""
    rng = np.random.default_rng(seed)
    img = np.empty((height, width, 3), np.float32)
    rows = np.arange(height)[:, None]
    horizon = height // 2
    sky = np.array([0.55, 0.7, 0.95], np.float32)
    ground = np.array([0.35, 0.45, 0.2], np.float32)
    img[:] = sky
    noise = rng.uniform(-0.15, 0.15, size=(height - horizon, width, 1)).astype(np.float32)
    shade = (rows[horizon:] / height)[..., None].astype(np.float32)
    img[horizon:] = ground + noise * shade
    img[horizon - 20:horizon + 25, width // 3:width // 2] = [0.6, 0.3, 0.25]
    return np.clip(img, 0, 1)


@pytest.fixture
def photo_path(tmp_path):
    from PIL import Image
    p = tmp_path / "scene.png"
    Image.fromarray((synthetic_photo() * 255).astype(np.uint8)).save(p)
    return p
