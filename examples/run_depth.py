"""Depth of one photo through the library API (what `make3d depth` does, in a few lines)."""

import sys
from pathlib import Path


def main(photo, out_dir):
    """Estimate depth of ``photo`` and write NAME.depth.npy and NAME.preview.png to ``out_dir``.

    Returns
    -------
    make3d.core.depth.DepthResult
    """
    from make3d.core.depth import estimate_depth
    from make3d.io.depthmaps import write_depth_npy, write_preview
    from make3d.io.images import read_image
    from make3d.io.models import load_model

    photo_data = read_image(photo)
    result = estimate_depth(photo_data.image, photo_data.intrinsics, load_model())
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(photo).stem
    write_depth_npy(out / f"{stem}.depth.npy", result.depth)
    write_preview(out / f"{stem}.preview.png", photo_data.image, result.depth)
    return result


if __name__ == "__main__":
    if len(sys.argv) != 3:
        sys.exit("usage: python examples/run_depth.py PHOTO OUT_DIR")
    main(sys.argv[1], sys.argv[2])
