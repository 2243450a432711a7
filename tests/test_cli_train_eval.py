"""`make3d train` and `make3d eval` end to end on a tiny synth dataset, and `depth --jobs`."""

import contextlib
import json
import math

import click
import numpy as np
import pytest
from PIL import Image

from conftest import synthetic_photo
from make3d.cli.main import cli
from make3d.core.camera import CameraIntrinsics
from make3d.core.pointwise import PointwiseModel
from make3d.io.datasets import open_dataset, write_synth_index, write_synth_sample
from make3d.io.models import load_model

W, H = 160, 120
SCENES = [("yard", 1.5, 12.0), ("street", 1.7, 20.0), ("garden", 1.3, 8.0),
          ("court", 1.6, 15.0)]


def one_blas_thread():
    """Limit BLAS to one thread where threadpoolctl is installed (see test_pipeline)."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:  # pragma: no cover - threadpoolctl is optional
        return contextlib.nullcontext()
    import scipy.linalg  # noqa: F401 - scipy has its own OpenBLAS: load it first

    return threadpool_limits(1)


def run_train(runner, synth_dir, out, *args):
    """``make3d train synth:DIR --out OUT ARGS...`` with one BLAS thread; the click result."""
    with one_blas_thread():
        return runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(out), *args])


def planar_sample(cam_height, wall_z, seed):
    """A textured ground plane and a fronto-parallel wall with their exact z-depth."""
    rng = np.random.default_rng(seed)
    k = CameraIntrinsics.from_fov(W, H, 60.0)
    xn = np.broadcast_to((np.arange(W) - k.cx) / k.fx, (H, W))
    yn = np.broadcast_to(((np.arange(H) - k.cy) / k.fy)[:, None], (H, W))
    zg = np.where(yn > 1e-9, cam_height / np.maximum(yn, 1e-9), np.inf)
    ground = zg < wall_z
    z = np.where(ground, zg, wall_z)
    noise = rng.uniform(-1, 1, (H, W))
    tone = 0.35 + 0.1 * ((np.floor(xn * z / 0.5) + np.floor(z / 0.5)) % 2) + 0.05 * noise
    wt = 0.5 + 0.15 * (((np.floor(yn * z / 0.25) % 2) * 0.5 + np.floor(xn * z / 0.5)) % 2)
    image = np.where(ground[..., None], np.stack([0.6 * tone, tone, 0.3 * tone], -1),
                     np.stack([wt, 0.55 * wt, 0.45 * wt], -1))
    return np.clip(image, 0, 1).astype(np.float32), z.astype(np.float32), k


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("synth")
    for i, (scene, cam_h, wall_z) in enumerate(SCENES):
        image, z, k = planar_sample(cam_h, wall_z, seed=i)
        write_synth_sample(root, i, image, z, k, meta={"scene": scene})
    write_synth_index(root, world="planar test scenes", count=len(SCENES))
    return root


@pytest.fixture(scope="module")
def trained(synth_dir, tmp_path_factory):
    """(CliRunner result, model path) of one `make3d train` run, shared by the tests."""
    from click.testing import CliRunner

    out = tmp_path_factory.mktemp("model") / "m.npz"
    with one_blas_thread():
        r = CliRunner().invoke(cli, ["--seed", "4", "train", f"synth:{synth_dir}", "--out",
                                     str(out), "--no-pointwise"])
    return r, out


@pytest.mark.slow
def test_train_writes_a_model_with_provenance(trained, synth_dir):
    r, out = trained
    assert r.exit_code == 0, r.output
    model = load_model(out)
    assert model.pointwise is None
    names = open_dataset(f"synth:{synth_dir}").sample_names
    td = model.meta["training_data"]
    assert td["images"] == names and td["datasets"] == [f"synth:{synth_dir}"]
    cmd = model.meta["command"]
    assert cmd.startswith("make3d ") and " train " in cmd
    assert f"synth:{synth_dir}" in cmd and "--no-pointwise" in cmd and f"--out {out.name}" in cmd
    assert "--seed 4" in cmd and str(out.parent) not in cmd
    assert model.meta["fit"]["train_images"] == len(SCENES)
    line = json.loads(r.stdout.strip().splitlines()[-1])
    assert line["model"] == str(out) and line["train_images"] == len(SCENES)


@pytest.mark.slow
def test_train_same_model_bytes_wherever_written_and_with_any_jobs(runner, synth_dir, tmp_path):
    # the metadata records what changes the model, not the output folder or the worker count
    small = ["--no-pointwise", "--setting", "work_long=128", "--setting", "work_short=96"]
    a, b = tmp_path / "a" / "m.npz", tmp_path / "b" / "m.npz"
    a.parent.mkdir(), b.parent.mkdir()
    assert run_train(runner, synth_dir, a, *small).exit_code == 0
    r = run_train(runner, synth_dir, b, *small, "--jobs", "2")
    assert r.exit_code == 0, r.output
    assert a.read_bytes() == b.read_bytes()


@pytest.mark.slow
def test_eval_json_summary(trained, synth_dir, runner):
    _, out = trained
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--model", str(out), "--json",
                            "--protocol", "all"])
    assert r.exit_code == 0, r.output
    lines = [json.loads(ln) for ln in r.stdout.strip().splitlines()]
    per_image, summary = lines[:-1], lines[-1]["summary"]
    assert len(per_image) == len(SCENES)
    assert [p["name"] for p in per_image] == open_dataset(f"synth:{synth_dir}").sample_names
    for key in ("rel", "log10", "rms", "delta1", "delta2", "delta3"):
        assert math.isfinite(summary[key]), key
        assert all(math.isfinite(p[key]) for p in per_image)
    assert summary["images"] == len(SCENES) and summary["protocol"] == "all"
    assert summary["n"] == len(SCENES) * W * H
    assert 0 <= summary["delta1"] <= summary["delta2"] <= summary["delta3"] <= 1
    # on its own training scenes the model is far better than chance
    assert summary["log10"] < 0.1 and summary["delta1"] > 0.7
    assert summary["scale"] == "none"


def test_eval_median_scale_forgives_a_wrong_scale(trained, synth_dir, runner, tmp_path):
    # a dataset 3x deeper than the model knows: metric errors grow, median-scaled ones do not
    _, out = trained
    deep = tmp_path / "deep"
    deep.mkdir()
    for s in open_dataset(f"synth:{synth_dir}"):
        i = int(s.name.split("/")[-1])
        write_synth_sample(deep, i, s.image, 3.0 * s.depth, s.intrinsics,
                           meta={"scene": s.scene})
    write_synth_index(deep, world="deep", count=len(SCENES))
    res = {}
    for scale in ("none", "median"):
        for spec in (synth_dir, deep):
            r = runner.invoke(cli, ["eval", f"synth:{spec}", "--model", str(out), "--json",
                                    "--protocol", "all", "--scale", scale])
            assert r.exit_code == 0, r.output
            res[scale, spec == deep] = json.loads(r.stdout.strip().splitlines()[-1])["summary"]
    assert res["none", True]["log10"] > res["none", False]["log10"] + 0.3  # log10(3) = 0.48
    assert abs(res["median", True]["log10"] - res["median", False]["log10"]) < 1e-3
    assert res["median", True]["scale"] == "median"


def test_train_refuses_to_overwrite(runner, synth_dir, tmp_path):
    out = tmp_path / "m.npz"
    out.write_bytes(b"keep me")
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(out)])
    assert r.exit_code == 2 and "--overwrite" in r.stderr
    assert out.read_bytes() == b"keep me"


def test_train_missing_dataset(runner, tmp_path):
    for spec in (f"synth:{tmp_path / 'nope'}", str(tmp_path / "nope")):
        r = runner.invoke(cli, ["train", spec, "--out", str(tmp_path / "m.npz")])
        assert r.exit_code == 1, r.output
        err = r.stderr.strip().splitlines()
        assert len(err) == 1 and "nope" in err[0] and err[0].startswith("make3d: error:")
        assert "Traceback" not in r.output
    assert not (tmp_path / "m.npz").exists()


def test_train_excluding_every_scene_fails_cleanly(runner, synth_dir, tmp_path):
    args = ["train", f"synth:{synth_dir}", "--out", str(tmp_path / "m.npz"), "--no-pointwise"]
    for scene, _, _ in SCENES:
        args += ["--exclude-scene", scene]
    r = runner.invoke(cli, args)
    assert r.exit_code == 1 and "Traceback" not in r.output
    # said so (it said 'no training point has true depth; check the dataset' until
    # 2026-12-22, which sent the user to the wrong place)
    assert "--exclude-scene excluded every sample" in r.stderr
    assert not (tmp_path / "m.npz").exists()


@pytest.mark.slow
def test_train_exclude_scene(runner, synth_dir, tmp_path):
    """--exclude-scene matches the samples' scene, and the model records what it used."""
    out = tmp_path / "m.npz"
    r = run_train(runner, synth_dir, out, "--no-pointwise", "--max-images", "2",
                  "--exclude-scene", "yard")
    assert r.exit_code == 0, r.output
    assert "excluded" in r.stderr
    meta = load_model(out).meta
    names = open_dataset(f"synth:{synth_dir}").sample_names
    assert meta["training_data"]["images"] == [names[1]]
    assert "--exclude-scene yard" in meta["command"] and "--max-images 2" in meta["command"]


def test_eval_corrupt_model(runner, synth_dir, tmp_path):
    m = tmp_path / "broken.npz"
    m.write_bytes(b"PK\x03\x04 definitely not a model")
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--model", str(m)])
    assert r.exit_code == 1
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "broken.npz" in err[0] and "Traceback" not in r.output
    assert r.stdout == ""


def test_eval_truncated_model(runner, synth_dir, tmp_path):
    from make3d.io.models import default_model_path

    m = tmp_path / "cut.npz"
    m.write_bytes(default_model_path().read_bytes()[:2000])
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--model", str(m)])
    assert r.exit_code == 1 and "cut.npz" in r.stderr and "Traceback" not in r.output


def test_eval_missing_dataset(runner, tmp_path):
    r = runner.invoke(cli, ["eval", f"synth:{tmp_path / 'nope'}"])
    assert r.exit_code == 1 and "nope" in r.stderr and "Traceback" not in r.output


def test_depth_jobs_2_same_as_jobs_1(runner, tmp_path):
    srcs = []
    for i, seed in enumerate((11, 12)):
        p = tmp_path / f"photo{i}.png"
        Image.fromarray((synthetic_photo(W, H, seed=seed) * 255).astype(np.uint8)).save(p)
        srcs.append(str(p))
    for jobs in ("1", "2"):
        r = runner.invoke(cli, ["depth", *srcs, "--out", str(tmp_path / f"j{jobs}"),
                                "--jobs", jobs, "--no-preview", "--json"])
        assert r.exit_code == 0, r.output
        assert len(r.stdout.strip().splitlines()) == 2
    for i in range(2):
        a = (tmp_path / "j1" / f"photo{i}.depth.npy").read_bytes()
        b = (tmp_path / "j2" / f"photo{i}.depth.npy").read_bytes()
        assert a == b


def _scaled_dir(root, scale, copies=1):
    """The planar scenes (``copies`` times, other noise) with every depth times ``scale``."""
    root.mkdir(parents=True)
    n = 0
    for c in range(copies):
        for scene, cam_h, wall_z in SCENES:
            image, z, k = planar_sample(cam_h * scale, wall_z * scale, seed=100 * c + n)
            write_synth_sample(root, n, image, z, k, meta={"scene": f"{scene}{scale}"})
            n += 1
    write_synth_index(root, world=f"planar x{scale}", count=n)
    return root


def _log10_error(model_path, spec):
    from make3d.core.depth import estimate_depth
    from make3d.core.metrics import compare_to_truth, summarise

    model = load_model(model_path)
    sums = [compare_to_truth(estimate_depth(s.image, s.intrinsics, model).depth, s.depth,
                             s.depth_kind, s.intrinsics) for s in open_dataset(spec)]
    return summarise(sums)["log10"]


@pytest.mark.slow
def test_balance_weighs_each_dataset_the_same(runner, tmp_path):
    # issue 2/3: mixing real and synthetic data, a large set must not swamp a small one
    near = _scaled_dir(tmp_path / "near", 1.0)              # 4 photos
    far = _scaled_dir(tmp_path / "far", 4.0, copies=3)      # 12 photos, 4 times as deep
    err = {}
    with one_blas_thread():
        for flag in ("", "--balance"):
            out = tmp_path / f"m{flag}.npz"
            r = runner.invoke(cli, ["train", f"synth:{near}", f"synth:{far}", "--out", str(out),
                                    "--no-pointwise"] + ([flag] if flag else []))
            assert r.exit_code == 0, r.output
            meta = load_model(out).meta
            assert ("--balance" in meta["command"]) == bool(flag)
            if flag:
                assert np.allclose(sorted(meta["balance"].values()), [2 / 3, 2.0], atol=1e-6)
            err[flag] = _log10_error(out, f"synth:{near}")
    # the near set holds 1/4 of the weight plain and 1/2 balanced: its error must drop
    assert err["--balance"] < err[""]


# --------------------------------------------------------------------- --setting (issue 2)

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_parse_settings_types_and_round_trip():
    from make3d.core.model import DEFAULT_SETTINGS, format_setting, parse_settings

    got = parse_settings(["sp_k=100", "sp_min_size=100", "work_long=1200", "work_short=900",
                          "sp_scales=0.8,1.6,5", "w_connect=0.123456789", "sp_k=90"])
    assert got == {"sp_k": 90.0, "sp_min_size": 100, "work_long": 1200, "work_short": 900,
                   "sp_scales": [0.8, 1.6, 5.0], "w_connect": 0.123456789}
    assert list(got) == ["sp_k", "sp_min_size", "work_long", "work_short", "sp_scales",
                         "w_connect"]
    for key, value in got.items():  # each of its default's type
        assert type(value) is type(DEFAULT_SETTINGS[key]), key
    assert parse_settings([format_setting(k, v) for k, v in got.items()]) == got
    assert format_setting("sp_k", 100.0) == "sp_k=100"


@pytest.mark.parametrize("item, words", [
    ("sp_k", "KEY=VALUE"), ("=3", "KEY=VALUE"), ("work_size=1200", "unknown setting"),
    ("sp_k=many", "sp_k"), ("sp_k=nan", "sp_k"), ("sp_k=-1", "sp_k"),
    ("sp_min_size=2.5", "whole number"), ("work_long=0", "work_long"),
    ("sp_scales=0.8,,5", "sp_scales"), ("sp_scales=1", "3 positive numbers"),
    ("sp_scales=1,2,3,4", "3 positive numbers"), ("work_long=10", "at least 16"),
    ("work_short=5000", "work_short <= work_long"), ("min_depth=0", "min_depth"),
    ("max_depth=0.1", "max_depth")])
def test_train_bad_setting_is_one_line_usage_error(runner, synth_dir, tmp_path, item, words):
    out = tmp_path / "m.npz"
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(out), "--no-pointwise",
                            "--setting", "sp_k=100", "--setting", item])
    assert r.exit_code == 2, r.output
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("make3d: error: --setting"), r.stderr
    assert words in err[0] and "Traceback" not in r.output
    assert not out.exists()


@pytest.mark.slow
def test_train_setting_goes_into_the_model_and_depth_uses_it(runner, synth_dir, tmp_path):
    from make3d.io.depthmaps import read_planes

    out = tmp_path / "m.npz"
    r = run_train(runner, synth_dir, out, "--no-pointwise", "--setting", "sp_k=100",
                  "--setting", "sp_min_size=50", "--setting", "work_long=128",
                  "--setting", "work_short=96")
    assert r.exit_code == 0, r.output
    model = load_model(out)
    s = model.settings
    assert s["sp_k"] == 100.0 and s["sp_min_size"] == 50 and isinstance(s["sp_min_size"], int)
    assert (s["work_long"], s["work_short"]) == (128, 96)
    assert s["sp_sigma"] == 0.5  # the others keep their defaults
    cmd = model.meta["command"]
    for item in ("sp_k=100", "sp_min_size=50", "work_long=128", "work_short=96"):
        assert f"--setting {item}" in cmd
    # `make3d depth` takes the settings from the model: a 128x96 working copy of 160x120
    photo = tmp_path / "p.png"
    Image.fromarray((synthetic_photo(W, H, seed=5) * 255).astype(np.uint8)).save(photo)
    r = runner.invoke(cli, ["depth", str(photo), "--model", str(out), "--out",
                            str(tmp_path / "o"), "--no-preview"])
    assert r.exit_code == 0, r.output
    assert read_planes(tmp_path / "o" / "p.planes.npz").labels.shape == (96, 128)
    # the default model's working copy is the photo itself (160x120 < 640x480)
    r = runner.invoke(cli, ["depth", str(photo), "--out", str(tmp_path / "d"), "--no-preview"])
    assert r.exit_code == 0, r.output
    assert read_planes(tmp_path / "d" / "p.planes.npz").labels.shape == (H, W)


def test_ablation_bench_bad_setting_exits_2(tmp_path):
    import subprocess
    import sys

    r = subprocess.run([sys.executable, str(ROOT / "bench" / "depth_ablation.py"),
                        str(tmp_path), "--setting", "sp_kk=100"],
                       capture_output=True, text=True)
    assert r.returncode == 2
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and "unknown setting 'sp_kk'" in err[0] and r.stdout == ""


@pytest.mark.slow
def test_ablation_bench_uses_the_settings(synth_dir, capsys):
    import importlib.util

    spec = importlib.util.spec_from_file_location("depth_ablation",
                                                  ROOT / "bench" / "depth_ablation.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    counts = {}
    with one_blas_thread():
        for k in (20.0, 400.0):
            bench.main([f"synth:{synth_dir}"], n_folds=2, as_json=True, pointwise=False,
                       max_points=500, overrides={"sp_k": k, "sp_min_size": 20})
            out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
            assert out["settings"] == {"sp_k": k, "sp_min_size": 20}
            assert out["photos"] == len(SCENES) and "full PP-MRF" in out["rows"]
            counts[k] = out["superpixels_mean"]
    assert counts[20.0] > counts[400.0] > 0  # a larger k merges more: fewer superpixels


@pytest.mark.slow
def test_train_auto_penalty_chooses_by_scene_cv_and_records_it(runner, synth_dir, tmp_path):
    out = tmp_path / "m.npz"
    r = run_train(runner, synth_dir, out, "--no-pointwise", "--shared-penalty", "auto",
                  "--band-penalty", "1", "--penalty-folds", "2", "--max-points", "300")
    assert r.exit_code == 0, r.output
    model = load_model(out)
    fit = model.meta["fit"]
    assert fit["band_penalty"] == 1.0 and fit["shared_penalty"] in (1e-3, 1e-2, 1e-1)
    assert sorted(fit["penalty_selection"]["scores"]) == ["0.001/1", "0.01/1", "0.1/1"]
    assert "2-fold leave-scene-out" in fit["penalty_selection"]["method"]
    cmd = model.meta["command"]
    assert "--shared-penalty auto --band-penalty 1 --penalty-folds 2" in cmd


def test_train_says_when_there_are_fewer_scenes_than_folds(runner, synth_dir, tmp_path):
    n = len({scene for scene, _, _ in SCENES})
    r = run_train(runner, synth_dir, tmp_path / "m.npz", "--no-pointwise", "--shared-penalty",
                  "auto", "--band-penalty", "1", "--penalty-folds", str(n + 1),
                  "--max-points", "300")
    assert r.exit_code == 0, r.output
    assert f"only {n} scenes: the cross-validation of --shared-penalty uses {n} folds, " \
           f"not --penalty-folds {n + 1}" in r.stderr


@pytest.mark.parametrize("value", ["-1", "lots", "nan", "inf", "1e400"])
def test_train_bad_penalty_is_a_usage_error(runner, synth_dir, tmp_path, value):
    out = tmp_path / "m.npz"
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(out), "--no-pointwise",
                            "--band-penalty", value])
    assert r.exit_code == 2, r.output
    assert "--band-penalty" in r.output and "'auto'" in r.output and not out.exists()


@pytest.mark.slow
def test_train_auto_pointwise_ridge_and_smoothness_by_scene_cv_and_records_them(
        runner, synth_dir, tmp_path, monkeypatch):
    from make3d.core import training

    monkeypatch.setattr(training, "POINTWISE_RIDGE_GRID", (10.0, 1e5))  # two candidates: faster
    monkeypatch.setattr(training, "POINTWISE_SMOOTHNESS_GRID", (1.0, 8.0))
    out = tmp_path / "m.npz"
    r = run_train(runner, synth_dir, out, "--pointwise-ridge", "auto", "--pointwise-smoothness",
                  "auto", "--penalty-folds", "2", "--max-points", "300", "--max-images", "2")
    assert r.exit_code == 0, r.output
    model = load_model(out)
    sel = model.meta["pointwise_selection"]
    chosen_r, chosen_s = model.meta["pointwise_ridge"], model.meta["pointwise_smoothness"]
    assert all("2-fold leave-scene-out" in m for m in sel["method"].values())
    # each kind's ridge and smoothness together, by the MAP's held-out error
    assert not sel["ridge_scores"]
    for kind in ("gaussian", "laplacian"):
        grid = sel["map_scores"][kind]
        assert sorted(grid, key=float) == ["10", "100000"]
        best = min(v for row in grid.values() for v in row.values())
        row = grid[f"{chosen_r[kind]:g}"]
        assert sorted(row, key=float) == ["1", "8"]
        assert row[f"{chosen_s[kind]:g}"] == best
    pm = PointwiseModel.from_arrays(model.pointwise)
    assert (pm.smoothness_gaussian, pm.smoothness_laplacian) == (chosen_s["gaussian"],
                                                                  chosen_s["laplacian"])
    assert ("--pointwise-ridge auto --pointwise-smoothness auto --penalty-folds 2"
            in model.meta["command"])


@pytest.mark.parametrize("value", ["-3", "inf"])
@pytest.mark.parametrize("flag", ["--pointwise-ridge", "--pointwise-smoothness"])
def test_train_bad_pointwise_ridge_is_a_usage_error(runner, synth_dir, tmp_path, flag, value):
    out = tmp_path / "m.npz"
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(out), flag, value])
    assert r.exit_code == 2
    assert flag in r.output and not out.exists()


def test_library_refuses_an_infinite_penalty(synth_dir):
    from make3d.core.training import train_depth_model
    from make3d.errors import InvalidInputError

    with pytest.raises(InvalidInputError, match="band_penalty must be a finite"):
        train_depth_model([], band_penalty=float("inf"))


def strict_json(line):
    """``json.loads`` that refuses NaN and Infinity (which are not JSON)."""
    def refuse(name):
        raise ValueError(f"{name} is not JSON")

    return json.loads(line, parse_constant=refuse)


def two_samples(root, unreadable=()):
    """A synth folder of the first two SCENES; the images of ``unreadable`` emptied."""
    root.mkdir()
    for i, (scene, cam_h, wall_z) in enumerate(SCENES[:2]):
        image, z, k = planar_sample(cam_h, wall_z, seed=i)
        write_synth_sample(root, i, image, z, k, meta={"scene": scene})
    write_synth_index(root, world="planar test scenes", count=2)
    for i in unreadable:
        (root / f"{i:06d}.png").write_bytes(b"")
    return root


def test_train_with_an_unreadable_sample_writes_the_model_and_exits_1(runner, tmp_path):
    data = two_samples(tmp_path / "data", unreadable=[1])
    out = tmp_path / "m.npz"
    r = run_train(runner, data, out, "--no-pointwise")
    assert r.exit_code == 1, r.output
    assert "Traceback" not in r.output
    assert load_model(out).meta["training_data"]["images"] == [f"{data.name}/000000"]
    assert strict_json(r.stdout.strip())["model"] == str(out)  # stdout: data only
    err = r.stderr.strip().splitlines()
    assert [ln for ln in err if "000001.png" in ln][0].startswith("make3d: error:")
    assert err[-1].startswith("make3d: error: 1 of 2 samples unreadable") and "m.npz" in err[-1]


def test_train_creates_a_missing_out_folder(runner, tmp_path):
    out = tmp_path / "new" / "sub" / "m.npz"
    r = run_train(runner, two_samples(tmp_path / "data"), out, "--no-pointwise")
    assert r.exit_code == 0, r.output
    assert load_model(out).n_features == 524


@pytest.mark.parametrize("where", ["file/m.npz", "file/sub/m.npz"])
def test_train_unwritable_out_fails_before_any_work(runner, synth_dir, tmp_path, where):
    (tmp_path / "file").write_text("in the way")
    r = run_train(runner, synth_dir, tmp_path / where)
    assert r.exit_code == 2, r.output                   # a usage error, as depth's --out
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("make3d: error: cannot write") and where in err[0]
    assert r.stdout == "" and "Traceback" not in r.output
    assert (tmp_path / "file").read_text() == "in the way"


def test_eval_point_method_needs_a_pointwise_model(runner, synth_dir, tmp_path):
    """Checked once, before any image: a usage error (2), not one failure per image."""
    from make3d.io.models import save_model

    m = load_model()
    m.pointwise = None
    save_model(tmp_path / "plane-only.npz", m)
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--model",
                            str(tmp_path / "plane-only.npz"), "--method", "point-gaussian",
                            "--json"])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "plane-only.npz" in err[0] and "--method plane" in err[0]
    assert r.stdout == ""


def test_eval_json_is_valid_when_every_image_fails(runner, tmp_path):
    data = two_samples(tmp_path / "data", unreadable=[0, 1])
    r = runner.invoke(cli, ["eval", f"synth:{data}", "--json"])
    assert r.exit_code == 1
    *images, last = r.stdout.strip().splitlines()
    summary = strict_json(last)["summary"]
    # a line per image, the failed ones too (they had none before 2026-12-22)
    assert [sorted(strict_json(x)) for x in images] == [["error", "name"]] * 2
    assert summary["images"] == 0 and summary["rel"] is None
    assert summary["failed"] == 2 and summary["skipped"] == 0
    err = r.stderr.strip().splitlines()   # one line per image, then that nothing was measured
    assert len(err) == 3 and "no pixel with true depth was evaluated" in err[-1]
    assert "Traceback" not in r.output


def test_eval_reports_skipped_samples_and_fails_when_nothing_was_measured(runner, synth_dir,
                                                                         tmp_path):
    import shutil

    data = tmp_path / "nan"
    shutil.copytree(synth_dir, data)
    for f in data.glob("*.depth.npy"):
        np.save(f, np.full(np.load(f).shape, np.nan, np.float32))
    r = runner.invoke(cli, ["eval", f"synth:{data}", "--json", "--max-images", "1"])
    assert r.exit_code == 1 and "no pixel with true depth was evaluated" in r.stderr
    summary = strict_json(r.stdout.strip().splitlines()[-1])["summary"]
    assert summary["n"] == 0
    r = runner.invoke(cli, ["eval", f"synth:{data}", "--max-images", "1"])
    assert r.exit_code == 1 and r.stdout == ""            # no table of nan
    # a good dataset: each image line says which truth it is
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--max-images", "1"])
    assert r.exit_code == 0 and "(z-depth truth" in r.stderr


@pytest.mark.parametrize("array, value, words", [("theta", np.nan, "theta has"),
                                                 ("feat_scale", 0.0, "feat_scale has")])
def test_eval_corrupt_model_arrays_fail_once_naming_the_model(runner, synth_dir, tmp_path,
                                                             array, value, words):
    from make3d.io.models import save_model

    m = load_model()
    getattr(m, array)[:] = value
    save_model(tmp_path / "bad.npz", m)
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--model", str(tmp_path / "bad.npz")])
    assert r.exit_code == 1
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "bad.npz" in err[0] and words in err[0], err
    assert r.stdout == ""


def test_eval_every_option_has_help():
    from make3d.cli.evaluate import evaluate

    assert all(p.help for p in evaluate.params if isinstance(p, click.Option)), \
        [p.name for p in evaluate.params if isinstance(p, click.Option) and not p.help]


def test_eval_point_method_needs_that_kind_of_pointwise_mrf(runner, synth_dir, tmp_path):
    from make3d.io.models import save_model

    m = load_model()
    pm = PointwiseModel.from_arrays(m.pointwise)
    pm.theta_laplacian = pm.v_laplacian = pm.u_laplacian = pm.floor_laplacian = None
    m.pointwise = pm.to_arrays()
    save_model(tmp_path / "gaussian-only.npz", m)
    r = runner.invoke(cli, ["eval", f"synth:{synth_dir}", "--model",
                            str(tmp_path / "gaussian-only.npz"), "--method", "point-laplacian"])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "gaussian-only.npz" in err[0] and "point-gaussian" in err[0]


def test_a_dataset_given_twice_is_warned(runner, synth_dir, tmp_path):
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", f"synth:{synth_dir}", "--out",
                            str(tmp_path / "m.npz"), "--no-pointwise", "--max-points", "100"])
    assert r.exit_code == 0 and "is given 2 times" in r.stderr


def test_exclude_scene_that_matches_nothing_is_warned(runner, synth_dir, tmp_path):
    out = tmp_path / "m.npz"
    r = run_train(runner, synth_dir, out, "--no-pointwise", "--max-points", "100",
                  "--exclude-scene", "nosuch")
    assert r.exit_code == 0 and "--exclude-scene nosuch matched no sample" in r.stderr
    # the points reported are those fitted (at most --max-points a photo)
    fit = load_model(out).meta["fit"]
    assert f"{fit['train_points']} points" in r.stderr


def test_balance_ignores_datasets_without_depth(runner, synth_dir, tmp_path):
    import shutil

    nodepth = tmp_path / "nodepth"
    shutil.copytree(synth_dir, nodepth)
    for f in nodepth.glob("*.depth.npy"):
        np.save(f, np.full(np.load(f).shape, np.nan, np.float32))
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(a), "--no-pointwise",
                            "--max-points", "100", "--balance"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", f"synth:{nodepth}", "--out", str(b),
                            "--no-pointwise", "--max-points", "100", "--balance"])
    ma, mb = load_model(a), load_model(b)
    assert list(mb.meta["balance"]) == [f"synth:{synth_dir}"]
    np.testing.assert_array_equal(ma.theta, mb.theta)


@pytest.mark.parametrize("command", [["train", "foo:/tmp", "--out", "m.npz"], ["eval", "foo:/tmp"]])
def test_an_unknown_dataset_kind_is_a_usage_error(runner, tmp_path, command):
    r = runner.invoke(cli, [c.replace("m.npz", str(tmp_path / "m.npz")) for c in command])
    assert r.exit_code == 2 and "unknown dataset kind 'foo'" in r.stderr
    assert "Traceback" not in r.output and not (tmp_path / "m.npz").exists()


def test_train_reports_a_bug_in_one_sample_and_trains_on_the_others(runner, synth_dir,
                                                                    tmp_path, monkeypatch):
    """An exception make3d did not foresee in one sample (a dataset reader's own error) was
    a traceback that stopped the whole run (audit 2026-12-22)."""
    import make3d.core.training as training

    real, calls = training.collect_scene_data, []

    def flaky(sample, settings):
        calls.append(sample.name)
        if len(calls) == 1:
            raise KeyError("a reader's own error")
        return real(sample, settings)
    monkeypatch.setattr(training, "collect_scene_data", flaky)
    out = tmp_path / "m.npz"
    r = runner.invoke(cli, ["train", f"synth:{synth_dir}", "--out", str(out), "--no-pointwise",
                            "--max-points", "100"])
    assert r.exit_code == 1, r.output
    assert "internal error (KeyError" in r.stderr and "Traceback" not in r.output
    assert "samples unreadable" in r.stderr and out.is_file()


def test_eval_names_failed_samples_as_good_ones_and_is_quiet_with_q(runner, tmp_path):
    """A failed sample's --json line was named 'synth:DIR[1]' where good ones are 'DIR/000001';
    -q and -qq did not quiet eval's per-image lines (audit 2026-12-22)."""
    data = two_samples(tmp_path / "data", unreadable=[1])
    r = runner.invoke(cli, ["eval", f"synth:{data}", "--json"])
    assert r.exit_code == 1
    names = [strict_json(x).get("name") for x in r.stdout.strip().splitlines()[:-1]]
    assert names == [f"{data.name}/000000", f"{data.name}/000001"]
    r = runner.invoke(cli, ["-q", "eval", f"synth:{data}"])
    err = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(err) == 1 and err[0].startswith("make3d: error:")   # the failure only


@pytest.mark.parametrize("args, says", [
    (["--seed", "-1", "train"], "'--seed': -1 is not in the range x>=0"),
    (["train", "--setting", "sp_sigma=1e9"], "sp_sigma must be at most 20"),
])
def test_train_option_values_out_of_range_are_usage_errors(runner, synth_dir, tmp_path, args,
                                                           says):
    """`--seed -1` was a traceback after all the features were made, sp_sigma=1e9 an internal
    error per sample (audit 2026-12-22)."""
    head, tail = args[:args.index("train") + 1], args[args.index("train") + 1:]
    r = runner.invoke(cli, head + [f"synth:{synth_dir}", "--out", str(tmp_path / "m.npz"),
                                   "--no-pointwise", *tail])
    assert r.exit_code == 2 and says in r.stderr and "Traceback" not in r.output
    assert not (tmp_path / "m.npz").exists()

