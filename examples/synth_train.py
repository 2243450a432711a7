"""Render a synthetic dataset, train a depth model on it and test it on other seeds.

The whole loop of ``make3d synth`` + ``make3d train`` + ``make3d eval`` through the library:

    python examples/synth_train.py OUT_DIR [COUNT]
"""

import sys
from pathlib import Path


def main(out_dir, count=40, size=(320, 240), world="outdoor"):
    """Render ``count`` training and ``count // 4`` test samples, train, evaluate.

    Returns
    -------
    dict
        ``model`` (path), ``train`` and ``test`` (folders), ``metric`` and
        ``median`` (pooled errors on the test samples, as ``make3d eval``).
    """
    from make3d.core.depth import estimate_depth
    from make3d.core.metrics import compare_to_truth, summarise
    from make3d.core.training import collect_scene_data, train_depth_model
    from make3d.io.datasets import open_dataset
    from make3d.io.models import save_model
    from make3d.sim.synth import SynthOptions, generate

    out = Path(out_dir)
    options = SynthOptions(world, *size)
    generate(out / "train", count, options, seed=0, resume=(out / "train").exists())
    generate(out / "test", max(1, count // 4), options, seed=1, resume=(out / "test").exists())
    train = open_dataset(f"synth:{out / 'train'}")
    rows = [collect_scene_data(s) for s in train]
    model = train_depth_model(rows, max_points=4000, meta={"training_data": str(out / "train")})
    save_model(out / "model.npz", model)
    sums = {"none": [], "median": []}
    for s in open_dataset(f"synth:{out / 'test'}"):
        depth = estimate_depth(s.image, s.intrinsics, model).depth
        for scale in sums:
            sums[scale].append(compare_to_truth(depth, s.depth, s.depth_kind, s.intrinsics,
                                                max_truth=80.0, scale=scale))
    return {"model": str(out / "model.npz"), "train": str(out / "train"),
            "test": str(out / "test"), "metric": summarise(sums["none"]),
            "median": summarise(sums["median"])}


if __name__ == "__main__":
    if len(sys.argv) not in (2, 3):
        sys.exit("usage: python examples/synth_train.py OUT_DIR [COUNT]")
    from make3d.errors import Make3DError

    try:
        r = main(sys.argv[1], int(sys.argv[2]) if len(sys.argv) == 3 else 40)
    except (Make3DError, ValueError) as exc:  # e.g. OUT_DIR holds a run with another COUNT
        sys.exit(f"synth_train: {exc}")
    print(f"test log10 {r['metric']['log10']:.3f} rel {r['metric']['rel']:.3f} "
          f"(median-scaled {r['median']['log10']:.3f} / {r['median']['rel']:.3f}); "
          f"model {r['model']}")
