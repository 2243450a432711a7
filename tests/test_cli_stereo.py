"""`make3d stereo` end to end on synthetic rectified pairs, and every kind of bad input."""

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

from make3d.cli.main import cli

OUTS = ("left.depth.npy", "left.depth.png", "left.preview.png", "left.planes.npz",
        "left.disparity.pfm", "left.confidence.png")
FOCAL, BASELINE, DISP = 200.0, 0.1, 12.0


def _texture(h, w, seed):
    rng = np.random.default_rng(seed)
    t = cv2.GaussianBlur(rng.uniform(0, 1, (h, w, 3)).astype(np.float32), (0, 0), 1.5)
    t = (t - t.min()) / (t.max() - t.min())
    return (t * 255).astype(np.uint8)


def write_pair(folder, *, disparity=DISP, h=120, w=176, right_size=None, dy=0, seed=2376609660):
    """Left/right PNGs of a textured fronto-parallel plane at a known disparity."""
    big = _texture(h + 20, w + 40, seed)
    d = int(disparity)
    left = big[10:10 + h, 20:20 + w]
    right = big[10 + dy:10 + dy + h, 20 + d:20 + d + w]   # right(x) = left(x + d)
    if right_size is not None:
        right = cv2.resize(right, right_size)
    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(left).save(folder / "left.png")
    Image.fromarray(right).save(folder / "right.png")
    return folder / "left.png", folder / "right.png"


def write_calib(path, *, w=176, h=120, focal=FOCAL, focal1=None, doffs=0.0, baseline_mm=100.0):
    focal1 = focal if focal1 is None else focal1
    cx = (w - 1) / 2
    path.write_text(f"cam0=[{focal} 0 {cx}; 0 {focal} {(h - 1) / 2}; 0 0 1]\n"
                    f"cam1=[{focal1} 0 {cx + doffs}; 0 {focal1} {(h - 1) / 2}; 0 0 1]\n"
                    f"doffs={doffs}\nbaseline={baseline_mm}\nwidth={w}\nheight={h}\nndisp=32\n")
    return path


@pytest.fixture
def pair(tmp_path):
    left, right = write_pair(tmp_path / "in")
    return left, right, write_calib(tmp_path / "in" / "calib.txt")


def test_stereo_writes_all_outputs(runner, pair, tmp_path):
    from make3d.io.depthmaps import read_planes
    from make3d.io.pfm import read_pfm

    left, right, calib = pair
    out = tmp_path / "out"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    for name in OUTS:
        assert (out / name).is_file(), name
    d = np.load(out / "left.depth.npy")
    assert d.dtype == np.float32 and d.shape == (120, 176) and np.isfinite(d).all()
    true_z = FOCAL * BASELINE / DISP
    assert abs(np.median(d[:, 40:]) - true_z) < 0.02 * true_z
    disp = read_pfm(out / "left.disparity.pfm")
    assert np.median(np.abs(disp[:, 40:] - DISP)) < 0.25
    conf = np.asarray(Image.open(out / "left.confidence.png"))
    assert conf.dtype == np.uint8 and conf.shape == (120, 176) and conf.max() > 100
    planes = read_planes(out / "left.planes.npz")
    assert planes.alpha.shape[0] == planes.labels.max() + 1
    png = np.asarray(Image.open(out / "left.depth.png"))
    np.testing.assert_allclose(png / 1000.0, d, atol=1e-3)
    lines = r.stdout.strip().splitlines()
    assert len(lines) == 1
    info = json.loads(lines[0])
    assert info["method"] == "sgbm+plane" and info["calibration"]["baseline_m"] == BASELINE
    assert info["row_offset_px"] < 1


@pytest.mark.parametrize("backend, fusion", [("sad", "none"), ("sgbm", "point-laplacian")])
def test_focal_and_baseline_instead_of_calib(runner, pair, tmp_path, backend, fusion):
    left, right, _ = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--focal-px", str(FOCAL),
                            "--baseline-m", str(BASELINE), "--out", str(out),
                            "--backend", backend, "--fusion", fusion, "--no-preview"])
    assert r.exit_code == 0, r.output
    assert not (out / "left.planes.npz").exists() and not (out / "left.preview.png").exists()
    d = np.load(out / "left.depth.npy")
    assert abs(np.nanmedian(d) - FOCAL * BASELINE / DISP) < 0.05


def test_kitti_calibration_file(runner, pair, tmp_path):
    left, right, _ = pair
    c = tmp_path / "calib_kitti.txt"
    p2 = f"{FOCAL} 0 87.5 0 0 {FOCAL} 59.5 0 0 0 1 0"
    p3 = f"{FOCAL} 0 87.5 {-FOCAL * BASELINE} 0 {FOCAL} 59.5 0 0 0 1 0"
    c.write_text(f"P0: {p2}\nP1: {p2}\nP2: {p2}\nP3: {p3}\n")
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(c), "--out",
                            str(tmp_path / "k"), "--fusion", "none", "--json"])
    assert r.exit_code == 0, r.output
    assert abs(json.loads(r.stdout)["calibration"]["baseline_m"] - BASELINE) < 1e-9


def test_existing_outputs_kept_unless_overwrite(runner, pair, tmp_path):
    left, right, calib = pair
    out = tmp_path / "o"
    args = ["stereo", str(left), str(right), "--calib", str(calib), "--out", str(out),
            "--fusion", "none"]
    assert runner.invoke(cli, args).exit_code == 0
    stamp = os.stat(out / "left.depth.npy").st_mtime_ns
    r = runner.invoke(cli, args)
    assert r.exit_code == 0 and "skipped" in r.stderr
    assert os.stat(out / "left.depth.npy").st_mtime_ns == stamp
    assert runner.invoke(cli, args + ["--overwrite"]).exit_code == 0
    assert os.stat(out / "left.depth.npy").st_mtime_ns != stamp


def _assert_failed_cleanly(r, out, match, code=1):
    assert r.exit_code == code, r.output
    assert "Traceback" not in r.output
    err = [ln for ln in r.stderr.strip().splitlines() if ln]
    assert len(err) == 1 and match in err[0], r.stderr
    if r.stdout:  # with --json: one line naming the error, as make3d depth prints
        lines = r.stdout.strip().splitlines()
        assert len(lines) == 1 and match in json.loads(lines[0])["error"], r.stdout
    assert not out.exists() or not any(out.iterdir())


def test_pair_of_different_sizes(runner, tmp_path):
    left, right = write_pair(tmp_path / "in", right_size=(160, 120))
    calib = write_calib(tmp_path / "in" / "calib.txt")
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out)])
    _assert_failed_cleanly(r, out, "one rectified pair")


def test_unrectified_pair(runner, tmp_path):
    left, right = write_pair(tmp_path / "in", dy=7)
    calib = write_calib(tmp_path / "in" / "calib.txt")
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out)])
    _assert_failed_cleanly(r, out, "not rectified")


def test_calibration_missing(runner, pair, tmp_path):
    left, right, _ = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--out", str(out)])
    assert r.exit_code == 2 and "calibration missing" in r.stderr
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--focal-px", "200",
                            "--out", str(out)])
    assert r.exit_code == 2 and "calibration missing" in r.stderr
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib",
                            str(tmp_path / "nope.txt"), "--out", str(out)])
    _assert_failed_cleanly(r, out, "does not exist", code=2)


@pytest.mark.parametrize("kw, match", [
    (dict(focal1=150.0), "inconsistent calibration"),
    (dict(doffs=0.0, w=640, h=480), "calibration is for 640x480"),
    (dict(baseline_mm=0.1), "in millimetres"),                # a baseline in metres
])
def test_calibration_inconsistent(runner, pair, tmp_path, kw, match):
    left, right, _ = pair
    calib = write_calib(tmp_path / "bad_calib.txt", **kw)
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out)])
    _assert_failed_cleanly(r, out, match)
    assert "bad_calib.txt" in r.stderr                        # the message names the file


def test_calibration_of_another_size_without_size_lines(runner, pair, tmp_path):
    """A full-size calib.txt with a quarter-size pair: its principal point gives it away."""
    left, right, _ = pair
    calib = write_calib(tmp_path / "big.txt", w=704, h=480)
    calib.write_text("".join(ln + "\n" for ln in calib.read_text().splitlines()
                             if not ln.startswith(("width", "height"))))
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out)])
    _assert_failed_cleanly(r, out, "principal point")


def _kitti_calib(path, *, names=("P2", "P3"), focal=FOCAL, baseline=0.1, w=176, h=120,
                 size=None):
    cx, cy = (w - 1) / 2, (h - 1) / 2
    lines = [f"{names[0]}: {focal} 0 {cx} 0 0 {focal} {cy} 0 0 0 1 0",
             f"{names[1]}: {focal} 0 {cx} {-focal * baseline} 0 {focal} {cy} 0 0 0 1 0"]
    if size is not None:
        lines.append(f"S_rect_02: {size[0]} {size[1]}")
    path.write_text("\n".join(lines) + "\n")
    return path


def test_kitti_calibrations(runner, pair, tmp_path):
    left, right, _ = pair
    ref = None
    for i, kw in enumerate([dict(), dict(names=("P0", "P1")),
                            dict(names=("P_rect_02", "P_rect_03"), size=(176, 120))]):
        calib = _kitti_calib(tmp_path / f"k{i}.txt", **kw)
        r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                                "--out", str(tmp_path / f"o{i}"), "--json", "--fusion", "none"])
        assert r.exit_code == 0, r.output
        median = json.loads(r.stdout)["median_m"]
        ref = median if ref is None else ref
        assert median == pytest.approx(ref) and median == pytest.approx(FOCAL * 0.1 / DISP,
                                                                        rel=0.05)
    calib = _kitti_calib(tmp_path / "ksize.txt", names=("P_rect_02", "P_rect_03"),
                         size=(1242, 375))
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out)])
    _assert_failed_cleanly(r, out, "1242x375")


def test_a_calibration_baseline_in_other_units_is_warned(runner, pair, tmp_path):
    """KITTI projections written in millimetres (a 100 m baseline) were taken silently,
    where --baseline-m 100 is warned (audit 2026-12-22)."""
    left, right, _ = pair
    calib = _kitti_calib(tmp_path / "mm.txt", baseline=100.0)
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(tmp_path / "o"), "--fusion", "none"])
    assert r.exit_code == 0, r.output
    assert "the baseline is 100 m, over 10 m" in r.stderr


def test_a_failed_pair_prints_a_json_error_line(runner, tmp_path):
    left, right = write_pair(tmp_path / "in", right_size=(160, 120))
    calib = write_calib(tmp_path / "in" / "calib.txt")
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(tmp_path / "o"), "--json"])
    assert r.exit_code == 1
    line = json.loads(r.stdout)
    assert line["input"] == str(left) and "one rectified pair" in line["error"]


def test_a_baseline_in_millimetres_by_mistake_is_warned_about(runner, pair, tmp_path):
    left, right, _ = pair
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--focal-px", str(FOCAL),
                            "--baseline-m", "100", "--fusion", "none",
                            "--out", str(tmp_path / "o")])
    assert r.exit_code == 0 and "warning" in r.stderr and "takes metres" in r.stderr


def test_the_planes_file_names_its_photo_and_the_searched_depths(runner, pair, tmp_path):
    """`make3d mesh` of a stereo result finds the photo, and stays within the searched range."""
    from make3d.io.depthmaps import read_planes
    from make3d.io.meshes import read_mesh

    left, right, calib = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out), "--no-preview", "--json"])
    assert r.exit_code == 0, r.output
    info = json.loads(r.stdout)
    pl = read_planes(out / "left.planes.npz")
    assert pl.meta["source"] == str(left.resolve())
    from make3d.io.models import load_model

    limits = load_model().settings
    lo, hi = info["disparity_range"]                # doffs = 0 here
    fb = FOCAL * 0.1
    assert pl.meta["max_depth"] == pytest.approx(
        min(limits["max_depth"], fb / lo) if lo > 0 else limits["max_depth"])
    assert pl.meta["min_depth"] == pytest.approx(max(fb / hi, limits["min_depth"]))
    model = tmp_path / "m.ply"
    r = runner.invoke(cli, ["mesh", str(out / "left.planes.npz"), "--out", str(model),
                            "--sky", "drop"])
    assert r.exit_code == 0, r.output
    z = -read_mesh(model).vertices[:, 2]           # +Y up, camera looking down -Z
    assert z.max() <= pl.meta["max_depth"] * 1.001


@pytest.mark.parametrize("text, match", [
    ("focal 200\n", "neither a Middlebury"),                       # no known format
    ("cam0=[200 0 87.5; 0 200 59.5; 0 0 1]\nbaseline=100\n", "no 'cam1=' line"),
])
def test_calibration_in_no_known_format_or_incomplete(runner, pair, tmp_path, text, match):
    left, right, _ = pair
    c = tmp_path / "c.txt"
    c.write_text(text)
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(c),
                            "--out", str(out)])
    _assert_failed_cleanly(r, out, match)
    assert "None" not in r.stderr and "c.txt" in r.stderr


def test_disparity_out_of_range(runner, pair, tmp_path):
    left, right, _ = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--focal-px", "200",
                            "--baseline-m", "0.1", "--max-disparity", "6", "--out", str(out)])
    _assert_failed_cleanly(r, out, "disparity out of range")


@pytest.mark.parametrize("option, value", [("--min-disparity", "nan"), ("--max-disparity", "inf"),
                                           ("--doffs", "nan"), ("--baseline-m", "inf")])
def test_non_finite_numbers_are_usage_errors(runner, pair, tmp_path, option, value):
    left, right, _ = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--focal-px", "200",
                            "--baseline-m", "0.1", option, value, "--out", str(out)])
    assert r.exit_code == 2 and option in r.stderr and "finite" in r.stderr, r.output
    assert "Traceback" not in r.output and not out.exists()


def test_missing_input_file(runner, pair, tmp_path):
    left, _, calib = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(tmp_path / "no.png"), "--calib",
                            str(calib), "--out", str(out)])
    _assert_failed_cleanly(r, out, "no such file")


def test_stereo_is_listed_in_help(runner):
    r = runner.invoke(cli, ["--help"])
    assert r.exit_code == 0 and "stereo" in r.output


def test_outputs_of_another_fusion_are_kept_or_removed(runner, pair, tmp_path):
    """Without --overwrite any existing output skips the pair (even one this run would not
    write); with it, the old run's files that this run does not write are removed."""
    left, right, calib = pair
    out = tmp_path / "o"
    args = ["stereo", str(left), str(right), "--calib", str(calib), "--out", str(out)]
    assert runner.invoke(cli, args).exit_code == 0
    for name in OUTS:
        if name != "left.planes.npz":
            (out / name).unlink()
    r = runner.invoke(cli, args + ["--fusion", "none"])
    assert r.exit_code == 0 and "skipped" in r.stderr and "left.planes.npz" in r.stderr
    assert os.listdir(out) == ["left.planes.npz"]
    (out / "right.depth.npy").write_bytes(b"x")     # not named after LEFT: kept
    r = runner.invoke(cli, args + ["--fusion", "none", "--no-preview", "--overwrite"])
    assert r.exit_code == 0, r.output
    assert sorted(os.listdir(out)) == ["left.confidence.png", "left.depth.npy",
                                       "left.depth.png", "left.disparity.pfm",
                                       "right.depth.npy"]


def test_a_failed_run_leaves_no_output_folder(runner, pair, tmp_path):
    left, right, calib = pair
    m = tmp_path / "broken.npz"
    m.write_bytes(b"PK\x03\x04 definitely not a model")
    out = tmp_path / "new" / "o"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib), "--out",
                            str(out), "--model", str(m)])
    assert r.exit_code == 1 and "broken.npz" in r.stderr and not (tmp_path / "new").exists()
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib",
                            str(tmp_path / "nope.txt"), "--out", str(out)])
    assert r.exit_code == 2 and not (tmp_path / "new").exists()


def _grey_pair(folder):
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("grey0.png", "grey1.png"):
        Image.fromarray(np.full((120, 176, 3), 128, np.uint8)).save(folder / name)
    return folder / "grey0.png", folder / "grey1.png"


@pytest.mark.parametrize("views", ["same image", "grey"])
def test_no_pixel_matched_without_fusion_fails_and_writes_nothing(runner, pair, tmp_path, views):
    """Regression: the same image twice (or two textureless views) with --fusion none wrote
    an all-NaN depth and then crashed formatting its median (None)."""
    left, _, calib = pair
    a, b = (left, left) if views == "same image" else _grey_pair(tmp_path / "g")
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(a), str(b), "--calib", str(calib), "--out", str(out),
                            "--fusion", "none", "--json"])
    _assert_failed_cleanly(r, out, "stereo matched no pixel")
    assert not out.exists()


def test_a_pair_that_barely_matches_warns_that_the_depth_is_monocular(runner, pair, tmp_path):
    left, right, calib = pair
    a, b = _grey_pair(tmp_path / "g")
    r = runner.invoke(cli, ["stereo", str(a), str(b), "--calib", str(calib), "--out",
                            str(tmp_path / "o"), "--no-preview"])
    assert r.exit_code == 0, r.output
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("make3d: warning:")]
    assert len(warnings) == 1 and "monocular" in warnings[0] and "0.0%" in warnings[0]
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib), "--out",
                            str(tmp_path / "good"), "--no-preview"])   # a real pair: no warning
    assert r.exit_code == 0 and "warning" not in r.stderr, r.output


def test_a_swapped_pair_is_named_and_called_swapped(runner, pair, tmp_path):
    left, right, calib = pair
    out = tmp_path / "o"
    r = runner.invoke(cli, ["stereo", str(right), str(left), "--calib", str(calib), "--out",
                            str(out)])
    _assert_failed_cleanly(r, out, "look swapped")
    line = r.stderr.strip().splitlines()[-1]
    assert str(right) in line and str(left) in line and "give the left view first" in line
    assert "lower the minimum disparity" not in line


def test_views_of_two_scenes_are_warned_about(runner, pair, tmp_path):
    """Views that share (almost) no feature and match little: perhaps not one pair."""
    left, _, calib = pair
    _, other = write_pair(tmp_path / "other", seed=7)
    r = runner.invoke(cli, ["stereo", str(left), str(other), "--calib", str(calib), "--out",
                            str(tmp_path / "o"), "--no-preview", "--json"])
    assert r.exit_code == 0, r.output
    summary = json.loads(r.stdout)
    assert summary["feature_matches"] < 20
    warnings = [ln for ln in r.stderr.splitlines() if ln.startswith("make3d: warning:")]
    assert len(warnings) == 1 and "may not be the two views of one rectified pair" in \
        warnings[0] and str(other) in warnings[0], r.stderr


def test_doffs_with_a_calibration_file_is_a_usage_error(runner, pair, tmp_path):
    left, right, calib = pair
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--doffs", "5", "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "--doffs goes with --focal-px" in r.stderr
    assert not (tmp_path / "o").exists()


def test_summary_line_copes_with_no_valid_depth(runner, pair, tmp_path, monkeypatch):
    import make3d.cli.stereo as cli_stereo

    left, right, calib = pair
    monkeypatch.setattr(cli_stereo, "run_pair", lambda *a, **k: {
        "left": str(left), "right": str(right), "method": "sgbm+none", "min_m": None,
        "median_m": None, "max_m": None, "stereo_valid_fraction": 0.5, "seconds": 0.1})
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib), "--out",
                            str(tmp_path / "o"), "--fusion", "none"])
    assert r.exit_code == 0 and "Traceback" not in r.output, r.output
    assert "no valid depth" in r.stderr


def test_outputs_written_meanwhile_by_another_run_are_kept(runner, pair, tmp_path, monkeypatch):
    """An output that appears after the skip check (another run into the same --out) is not
    replaced: the pair is skipped and none of this run's files stays."""
    import make3d.io.pfm as pfm

    left, right, calib = pair
    out = tmp_path / "o"
    real = pfm.write_pfm

    def and_another_run(path, data):
        real(path, data)
        (out / "left.planes.npz").write_bytes(b"the other run's")

    monkeypatch.setattr(pfm, "write_pfm", and_another_run)
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib), "--out",
                            str(out), "--fusion", "none", "--json"])
    assert r.exit_code == 0, r.output
    assert "skipped" in r.stderr and "left.planes.npz was written meanwhile" in r.stderr
    assert os.listdir(out) == ["left.planes.npz"]
    assert (out / "left.planes.npz").read_bytes() == b"the other run's"


def test_readme_says_which_files_stereo_writes():
    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text(encoding="utf-8")
    para = readme[readme.index("`make3d stereo` writes"):].split("\n\n")[0]
    assert "same four files" not in para
    assert "`NAME.planes.npz` only with the default `--fusion plane`" in " ".join(para.split())


def test_fusion_needing_a_pointwise_model_names_the_fusion_option(runner, pair, tmp_path):
    from make3d.io.models import load_model, save_model

    left, right, calib = pair
    m = load_model()
    m.pointwise = None
    save_model(tmp_path / "plane-only.npz", m)
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib), "--model",
                            str(tmp_path / "plane-only.npz"), "--fusion", "point-laplacian",
                            "--out", str(tmp_path / "o")])
    assert r.exit_code == 2 and "--fusion point-laplacian" in r.stderr
    assert "--method" not in r.stderr and not (tmp_path / "o").exists()


def test_stereo_speed_bench_on_one_pair(tmp_path, capsys):
    """bench/stereo.py --speed-only on a Middlebury 2014-layout folder of one textured pair."""
    import argparse
    import importlib.util

    from make3d.io.pfm import write_pfm

    scene = tmp_path / "data" / "plane"
    left, right = write_pair(scene)
    left.rename(scene / "im0.png"), right.rename(scene / "im1.png")
    write_calib(scene / "calib.txt")
    write_pfm(scene / "disp0GT.pfm", np.full((120, 176), DISP, np.float32))
    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location("bench_stereo", root / "bench" / "stereo.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    bench.main_speed_only(argparse.Namespace(data=str(tmp_path / "data"), no_skimage=True,
                                             max_scenes=None, repeats=1))
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 2 and out[0].split()[1] == "176x120" and out[0].endswith("x")
    ratio = float(out[0].split()[-1].rstrip("x"))
    assert ratio > 0 and out[1].startswith("fused / SGBM, median over 1 pairs: ")


def test_disparity_limits_out_of_order_name_the_flags(runner, pair, tmp_path):
    left, right, calib = pair
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib), "--out",
                            str(tmp_path / "o"), "--min-disparity", "40",
                            "--max-disparity", "20"])
    assert r.exit_code == 2
    assert "--max-disparity (20) must be above --min-disparity (40)" in r.stderr
    assert not (tmp_path / "o").exists()


def test_planes_file_of_a_stereo_result_follows_its_depth(runner, tmp_path):
    # a box (disparity 30 px) in front of a wall (10 px): the fused MRF's planes of superpixels
    # across the box's edge reached past the scene (edge-on, or behind the camera); the planes
    # file is refitted to the depth map, so a mesh of it stays in the scene
    from make3d.core.camera import scale_intrinsics
    from make3d.core.depth import planes_to_depth
    from make3d.io.depthmaps import read_planes

    h, w = 480, 640
    wall, box = _texture(h, w + 60, 11), _texture(h, w + 60, 12)
    left, right = wall[:, :w].copy(), wall[:, 10:10 + w].copy()
    left[150:330, 250:420] = box[150:330, 250:420]
    right[150:330, 220:390] = box[150:330, 250:420]
    folder = tmp_path / "in"
    folder.mkdir()
    Image.fromarray(left).save(folder / "l.png")
    Image.fromarray(right).save(folder / "r.png")
    calib = write_calib(folder / "calib.txt", w=w, h=h, focal=500.0)
    r = runner.invoke(cli, ["stereo", str(folder / "l.png"), str(folder / "r.png"), "--calib",
                            str(calib), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0, r.output
    d = np.load(tmp_path / "o" / "l.depth.npy")
    p = read_planes(tmp_path / "o" / "l.planes.npz")
    with np.errstate(all="ignore"):
        zp = planes_to_depth(p.labels, p.alpha, p.intrinsics, scale_intrinsics(p.intrinsics, w, h),
                             {"min_depth": 1e-3, "max_depth": 1e6})
    assert (np.abs(zp / d - 1) > 0.1).mean() < 0.03      # the MRF's own planes: 3.45 %
    assert np.nanmax(zp) < 3 * np.nanmax(d)              # the MRF's: edge-on (1e6 here)
    assert np.nanmin(zp) > 0.5 * np.nanmin(d)


@pytest.mark.parametrize("h, w", [(160, 224), (480, 720)])
def test_a_roughly_rectified_pair_is_warned_about(runner, tmp_path, h, w):
    # rows 1 px apart: accepted (under MAX_ROW_OFFSET_PX), but matching degrades, so say so;
    # also on a pair over 480 px, whose features are found on a shrunk copy
    left, right = write_pair(tmp_path / "in", dy=1, h=h, w=w)
    calib = write_calib(tmp_path / "in" / "calib.txt", w=w, h=h)
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(tmp_path / "o"), "--fusion", "none", "--no-preview",
                            "--json"])
    assert r.exit_code == 0, r.output
    assert abs(json.loads(r.stdout)["row_offset_px"] - 1.0) < 0.2
    assert "px apart vertically" in r.stderr and "rectified only roughly" in r.stderr
    # a rectified pair: no such warning
    left, right = write_pair(tmp_path / "in2", h=h, w=w)
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(tmp_path / "o2"), "--fusion", "none", "--no-preview"])
    assert r.exit_code == 0 and "apart vertically" not in r.stderr


def test_a_missing_calibration_is_an_error_even_when_outputs_exist(runner, pair, tmp_path):
    left, right, calib = pair
    out = tmp_path / "out"
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib", str(calib),
                            "--out", str(out), "--fusion", "none", "--no-preview"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(cli, ["stereo", str(left), str(right), "--calib",
                            str(tmp_path / "nonexist.txt"), "--out", str(out)])
    assert r.exit_code == 2 and "skipped" not in r.stderr
    assert "nonexist.txt does not exist" in r.stderr and "Traceback" not in r.output
