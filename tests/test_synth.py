"""make3d synth: the dataset writer, determinism, resume and bad input (issue 3)."""

import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pybullet")

from make3d.cli.main import cli  # noqa: E402
from make3d.core.training import truth_range  # noqa: E402
from make3d.errors import FormatError, InvalidInputError  # noqa: E402
from make3d.io.datasets import open_dataset  # noqa: E402
from make3d.sim.synth import SynthOptions, generate, sample_seed  # noqa: E402

SMALL = SynthOptions("outdoor", 48, 36)


def _files(folder):
    return {n: (folder / n).read_bytes() for n in sorted(os.listdir(folder))}


def test_same_seed_byte_identical_any_jobs(tmp_path, monkeypatch):
    a, b, c = tmp_path / "a", tmp_path / "b", tmp_path / "c"
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    import tempfile
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    monkeypatch.setenv("TMPDIR", str(scratch))  # the spawned workers' default too
    generate(a, 4, SMALL, seed=3)
    generate(b, 4, SMALL, seed=3, jobs=2)
    # the pool's workers are terminated without World.close: no texture folder is left over
    assert os.listdir(scratch) == []
    generate(c, 4, SMALL, seed=4)
    fa, fb = _files(a), _files(b)
    assert fa == fb
    assert fa["000001.png"] != _files(c)["000001.png"]
    assert {"000000.png", "000000.depth.npy", "000000.depth.png", "000000.seg.png",
            "000000.json", "dataset.json"} <= set(fa)


def test_sample_depends_only_on_seed_and_index(tmp_path):
    generate(tmp_path / "all", 3, SMALL, seed=1)
    # rendering sample 2 in a fresh process-level world gives the same bytes
    from make3d.sim import make_world
    from make3d.sim.synth import render_sample, write_sample
    (tmp_path / "one").mkdir()
    with make_world("outdoor", width=48, height=36) as w:
        s = sample_seed(1, 2)
        main, extras, info = render_sample(w, s, SMALL)
        write_sample(tmp_path / "one", 2, main, extras, info, SMALL, s)
    for ext in ("png", "depth.npy", "json"):
        assert (tmp_path / "one" / f"000002.{ext}").read_bytes() == \
            (tmp_path / "all" / f"000002.{ext}").read_bytes()


def test_reader_and_truth(tmp_path):
    generate(tmp_path, 3, SynthOptions("outdoor", 64, 48), seed=0)
    ds = open_dataset(f"synth:{tmp_path}")
    assert len(ds) == 3
    s = max(ds, key=lambda x: x.meta["sky"].mean())  # one that sees the sky
    assert s.depth_kind == "z" and s.truth == "synthetic"
    assert s.image.shape == (48, 64, 3) and s.depth.shape == (48, 64)
    rec = json.loads((tmp_path / "000000.json").read_text())
    assert rec["labels"]["background"] == "sky" and rec["files"]
    sky = s.meta["sky"]
    assert sky.any() and np.isnan(s.depth[sky]).all() and np.isfinite(s.depth[~sky]).all()
    # the 16-bit PNG holds the same depth in millimetres
    import cv2
    mm = cv2.imread(s.meta["image_path"].replace(".png", ".depth.png"), cv2.IMREAD_UNCHANGED)
    assert mm.dtype == np.uint16
    fin = np.isfinite(s.depth) & (s.depth < 65.5)
    assert np.abs(mm[fin] / 1000.0 - s.depth[fin]).max() <= 0.0005 + 1e-6
    assert (mm[s.depth >= 65.5] == 65535).all()  # saturates, as make3d depth's PNG
    assert (mm[np.isnan(s.depth)] == 0).all()
    # training sees the sky as the farthest range
    r = truth_range(s, max_range=80.0)
    assert (r[sky] == 80.0).all()
    near = ~sky & (s.depth < 50)  # range >= z: whatever is finite stays within the cap
    assert np.isfinite(r[near]).all() and not (r[~sky] > 80).any()
    assert np.isnan(truth_range(s)[sky]).all()


@pytest.mark.parametrize("n", [1, 2, 3])
def test_no_view_repeats_the_main_one(n):
    from make3d.sim import make_world

    with make_world("outdoor", width=32, height=24) as world:
        world.reset(seed=4)
        poses = world.view_poses(n)
        assert len(poses) == n
        for T in poses:   # each view is moved (an arc of +-20 degrees)
            assert np.linalg.norm(T[:3, 3] - world.world_from_camera[:3, 3]) > 0.05
        if n == 2:        # symmetric about the main view
            assert np.allclose(np.linalg.norm(poses[0][:3, 3] - world.world_from_camera[:3, 3]),
                               np.linalg.norm(poses[1][:3, 3] - world.world_from_camera[:3, 3]))


def test_a_view_swung_into_a_wall_is_swung_less():
    """Indoor sample 0 of ``--seed 4``: the second view's camera went through the wall
    (median depth 0.27 m against the main view's 2.5 m)."""
    from make3d.sim import make_world
    from make3d.sim.synth import sample_seed
    from make3d.sim.world import MIN_VIEW_DEPTH_RATIO

    with make_world("indoor", width=96, height=72) as world:
        main, _ = world.reset(seed=sample_seed(4, 0))
        ref = np.nanmedian(main.depth)
        nominal = world.view_poses(2, main.depth)
        views = world.render_views(2, main.depth)
        medians = [np.nanmedian(v.depth) for v in views]
        assert min(medians) >= MIN_VIEW_DEPTH_RATIO * ref
        # the blocked view was rendered from a nearer pose, and that is the pose returned
        moved = [not np.allclose(v.world_from_camera, T) for v, T in zip(views, nominal)]
        assert moved == [False, True]
        assert not np.allclose(views[1].world_from_camera, world.world_from_camera)


def test_stereo_and_views_files(tmp_path):
    generate(tmp_path, 1, SynthOptions("outdoor", 48, 36, stereo_baseline_m=0.12, views=2))
    rec = json.loads((tmp_path / "000000.json").read_text())
    assert rec["stereo"]["baseline_m"] == 0.12
    for n in ("000000.right.png", "000000.right.depth.npy", "000000.view01.png",
              "000000.view02.depth.npy"):
        assert (tmp_path / n).is_file() and n in rec["files"]
    assert len(rec["views"]) == 2 and np.asarray(rec["views"][0]["world_from_camera"]).shape == (4, 4)
    right = np.load(tmp_path / "000000.right.depth.npy")
    assert right.shape == (36, 48) and right.dtype == np.float32


def test_reader_gives_true_disparity_of_a_stereo_pair(tmp_path):
    generate(tmp_path, 1, SynthOptions("outdoor", 160, 120, stereo_baseline_m=0.3))
    s = open_dataset(f"synth:{tmp_path}")[0]
    assert s.meta["stereo_baseline_m"] == 0.3
    with np.errstate(divide="ignore"):
        np.testing.assert_allclose(s.disparity, s.intrinsics.fx * 0.3 / s.depth, rtol=1e-5)
    nonocc = s.meta["mask_nonocc"]
    assert nonocc.dtype == bool and 0.5 < nonocc.mean() < 1.0
    assert not nonocc[~np.isfinite(s.disparity)].any()          # no sky
    # the right image seen through the true disparity is the left image
    from PIL import Image
    left = np.asarray(Image.open(s.meta["image_path"]).convert("RGB"), np.float64)
    right = np.asarray(Image.open(s.meta["image_right_path"]).convert("RGB"), np.float64)
    r, c = np.nonzero(nonocc)
    xr = np.rint(c - s.disparity[r, c]).astype(int)
    err_true = np.mean(np.abs(left[r, c] - right[r, xr]))
    err_off = np.mean(np.abs(left[r, c] - right[r, np.clip(xr + 2, 0, 159)]))
    assert err_true < 0.3 * err_off


def test_resume_finishes_an_interrupted_run(tmp_path):
    ref = tmp_path / "ref"
    generate(ref, 4, SMALL, seed=2)
    run = tmp_path / "run"
    generate(run, 4, SMALL, seed=2)
    # simulate a kill during sample 2 and 3: their JSON never written, a temp file left
    for n in ("000002.json", "000003.json", "000003.png"):
        os.remove(run / n)
    (run / ".000003.depth.npy.abc.part").write_bytes(b"half")
    with pytest.raises(FormatError, match="incomplete"):
        open_dataset(f"synth:{run}")
    with pytest.raises(FormatError, match="--resume"):
        generate(run, 4, SMALL, seed=2)
    with pytest.raises(InvalidInputError, match="seed"):
        generate(run, 4, SMALL, seed=9, resume=True)
    out = generate(run, 4, SMALL, seed=2, resume=True)
    assert out["skipped"] == 2 and out["rendered"] == 2
    assert _files(run) == _files(ref)
    assert len(open_dataset(f"synth:{run}")) == 4


def test_overwrite_starts_again(tmp_path):
    generate(tmp_path, 2, SMALL, seed=0)
    out = generate(tmp_path, 2, SMALL, seed=5, overwrite=True)
    assert out["rendered"] == 2 and json.loads((tmp_path / "dataset.json").read_text())["seed"] == 5


def test_an_interrupted_run_keeps_only_whole_samples(tmp_path, monkeypatch):
    """Ctrl-C while a sample was being written left its first files behind (audit
    2026-12-22): the run's clean-up removes them, and --resume renders the sample again."""
    import make3d.sim.synth as synth

    ref = tmp_path / "ref"
    generate(ref, 3, SMALL, seed=2)
    real = synth.write_synth_sample

    def cut(folder, index, image, depth, *args, **kwargs):
        if index == 1:     # the photo is written, then the user presses Ctrl-C
            (Path(folder) / f"{index:06d}.png").write_bytes(b"half a photo")
            raise KeyboardInterrupt
        return real(folder, index, image, depth, *args, **kwargs)
    monkeypatch.setattr(synth, "write_synth_sample", cut)
    run = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        generate(run, 3, SMALL, seed=2)
    assert sorted(n for n in os.listdir(run) if n[0].isdigit() and n.startswith("000001")) == []
    monkeypatch.setattr(synth, "write_synth_sample", real)
    # a sample whose photo was deleted since counts as incomplete too, and is rendered again
    os.remove(run / "000000.png")
    out = generate(run, 3, SMALL, seed=2, resume=True)
    assert out["rendered"] == 3 and _files(run) == _files(ref)


def test_overwrite_that_cannot_remove_a_file_says_so_and_keeps_whole_samples(tmp_path,
                                                                             monkeypatch):
    """A file that could not be removed (chattr +i) was a PermissionError traceback, with
    the dataset half-deleted (audit 2026-12-22)."""
    generate(tmp_path, 2, SMALL, seed=0)
    real = os.remove

    def stuck(path, *args, **kwargs):
        if str(path).endswith("000001.png"):
            raise PermissionError(1, "Operation not permitted")
        return real(path, *args, **kwargs)
    monkeypatch.setattr(os, "remove", stuck)
    with pytest.raises(FormatError, match=r"cannot replace the dataset .*000001\.png: "
                                          r"Operation not permitted"):
        generate(tmp_path, 2, SMALL, seed=5, overwrite=True)
    monkeypatch.setattr(os, "remove", real)
    left = {n.split(".")[0] for n in os.listdir(tmp_path) if n[0].isdigit()}
    # the JSON files went first: what is left are files of no sample (000001.png), never a
    # sample that looks whole but has lost its photo or depth
    assert not any((tmp_path / f"{stem}.json").exists() for stem in left)


def test_one_damaged_sample_fails_alone_in_eval(runner, tmp_path):
    """A sample without its depth, or with a garbage JSON, made eval and train refuse the
    whole folder (audit 2026-12-22)."""
    generate(tmp_path, 3, SMALL, seed=0)
    os.remove(tmp_path / "000001.depth.npy")
    (tmp_path / "000002.json").write_text("{garbage")
    ds = open_dataset(f"synth:{tmp_path}")
    assert len(ds) == 3 and ds[0].depth is not None
    for i, says in ((1, "no .png or .depth.npy"), (2, "unreadable sample JSON")):
        with pytest.raises(FormatError, match=says):
            ds[i]
    r = runner.invoke(cli, ["eval", f"synth:{tmp_path}", "--json"])
    assert r.exit_code == 1
    lines = [json.loads(x) for x in r.stdout.splitlines()]
    assert [("error" in x) for x in lines[:-1]] == [False, True, True]
    assert lines[-1]["summary"]["images"] == 1 and lines[-1]["summary"]["failed"] == 2


@pytest.mark.parametrize("kw, err, match", [
    (dict(count=-1), InvalidInputError, "count"),
    (dict(seed=-2), InvalidInputError, "seed"),
    (dict(jobs=0), InvalidInputError, "jobs"),
])
def test_bad_arguments(tmp_path, kw, err, match):
    args = dict(count=1, seed=0, jobs=1) | kw
    with pytest.raises(err, match=match):
        generate(tmp_path, args.pop("count"), SMALL, **args)


@pytest.mark.parametrize("kw, match", [
    (dict(world="moon"), "unknown world"),
    (dict(width=100000, height=100000), "too large"),
    (dict(detail=0), "detail"),
    (dict(stereo_baseline_m=-0.1), "baseline"),
])
def test_bad_options(kw, match):
    with pytest.raises(InvalidInputError, match=match):
        SynthOptions(**kw)


def test_cli_synth(runner, tmp_path):
    out = tmp_path / "d"
    r = runner.invoke(cli, ["--seed", "1", "synth", "outdoor", "--count", "2", "--size", "40x30",
                            "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    lines = [json.loads(line) for line in r.stdout.splitlines()]
    assert [d["index"] for d in sorted(lines, key=lambda d: d["index"])] == [0, 1]
    assert "2 rendered" in r.stderr
    assert len(open_dataset(f"synth:{out}")) == 2
    # exists already: one line, exit 1
    r = runner.invoke(cli, ["synth", "outdoor", "--count", "2", "--out", str(out)])
    assert r.exit_code == 1 and "--resume" in r.stderr and "Traceback" not in r.output
    r = runner.invoke(cli, ["--seed", "1", "synth", "outdoor", "--count", "3", "--size", "40x30",
                            "--out", str(out), "--resume"])
    assert r.exit_code == 0 and "1 rendered, 2 kept" in r.stderr


@pytest.mark.parametrize("args, code, match", [
    # usage errors exit 2 (click), failures of a valid request 1
    (["synth", "moon", "--count", "1"], 2, "'moon' is not one of"),
    (["synth", "outdoor", "--count", "-3"], 2, "count"),
    (["synth", "outdoor", "--count", "1", "--stereo", "-1"], 2, "--stereo"),
    (["synth", "outdoor", "--count", "1", "--stereo", "nan"], 2, "--stereo"),
    (["synth", "outdoor", "--count", "1", "--stereo", "1e6"], 2, "--stereo"),
    (["synth", "outdoor", "--count", "1", "--size", "12x12"], 2, "at least 16"),
    (["synth", "outdoor", "--count", "1", "--size", "big"], 2, "WIDTHxHEIGHT"),
    (["synth", "outdoor", "--count", "1", "--size", "90000x90000"], 2, "too large"),
    (["synth", "outdoor", "--count", "1", "--detail", "9"], 2, "detail"),
])
def test_cli_bad_input(runner, tmp_path, args, code, match):
    r = runner.invoke(cli, args + ["--out", str(tmp_path / "x")])
    assert r.exit_code == code, r.output
    assert match in r.stderr and "Traceback" not in r.output


def test_cli_unwritable_folder(runner, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    r = runner.invoke(cli, ["synth", "outdoor", "--count", "1", "--out", str(blocker / "sub")])
    # a usage error (exit 2), as an unwritable --out of the other commands
    assert r.exit_code == 2 and "cannot create" in r.stderr and "Traceback" not in r.output
    # a folder without write permission (checked with os.access, as root may write anyway)
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr(os, "access", lambda path, mode: real(path, mode) and not (
        str(path) == str(ro) and mode & os.W_OK))
    r = runner.invoke(cli, ["synth", "outdoor", "--count", "1", "--out", str(ro)])
    assert r.exit_code == 2 and "not writable" in r.stderr
    assert os.listdir(ro) == []


def test_without_pybullet_nothing_is_written(runner, tmp_path, monkeypatch):
    """The rerun after installing pybullet must not find a half-made dataset."""
    import make3d.sim.camera as cam

    monkeypatch.setattr(cam, "_PYBULLET", None)
    monkeypatch.setitem(sys.modules, "pybullet", None)       # import pybullet fails
    r = runner.invoke(cli, ["synth", "outdoor", "--count", "1", "--out", str(tmp_path / "d")])
    assert r.exit_code == 1 and "pip install pybullet" in r.stderr and "Traceback" not in r.output
    assert not (tmp_path / "d").exists()


def test_stereo_weight_learned_on_synthetic_pairs(tmp_path):
    """The glue `make3d train` uses: stereo_pair -> fusion_case -> fit_stereo_weight."""
    from make3d.core.pointwise import PointwiseModel
    from make3d.core.stereo import fit_stereo_weight, fusion_case
    from make3d.io.datasets import stereo_pair
    from make3d.io.models import load_model

    generate(tmp_path, 2, SynthOptions("outdoor", 160, 120, stereo_baseline_m=0.3))
    model = load_model()               # the shipped one
    pm = PointwiseModel.from_arrays(model.pointwise)
    cases = []
    for s in open_dataset(f"synth:{tmp_path}"):
        left, right, calib = stereo_pair(s)
        assert calib.baseline_m == 0.3 and calib.ndisp >= np.nanmax(s.disparity)
        cases.append(fusion_case(left, right, calib, s.depth, pm.grid_shape,
                                 settings=model.settings))
    f, errors = fit_stereo_weight(cases, pm, grid=(1.0, 8.0, 64.0))
    assert f in errors and errors[f] == min(errors.values())
    # stereo of a rendered pair is good: trusting it more helps
    assert errors[8.0] < errors[1.0]


def test_train_learns_the_stereo_weight_from_stereo_pairs(tmp_path, runner):
    from make3d.core.pointwise import PointwiseModel
    from make3d.core.stereo import STEREO_WEIGHT_GRID
    from make3d.io.models import load_model

    data = tmp_path / "pairs"
    generate(data, 2, SynthOptions("outdoor", 160, 120, stereo_baseline_m=0.3))
    generate(tmp_path / "mono", 1, SynthOptions("outdoor", 160, 120))
    out = tmp_path / "m.npz"
    r = runner.invoke(cli, ["train", f"synth:{data}", f"synth:{tmp_path / 'mono'}",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "learned on 2 stereo pairs" in r.stderr
    m = load_model(out)
    sw = m.meta["stereo_weight"]
    assert sw["pairs"] == 2 and sw["factor"] in STEREO_WEIGHT_GRID
    assert set(sw["log10_by_factor"]) == {str(g) for g in STEREO_WEIGHT_GRID}
    assert PointwiseModel.from_arrays(m.pointwise).stereo_weight == sw["factor"]


def test_texture_folders_of_killed_runs_are_swept(tmp_path, monkeypatch):
    """After a SIGKILL a pool's texture folder (~5 MB) stayed in the temporary folder for
    good (audit 2026-12-22); the next pool run removes those whose process is gone."""
    import tempfile

    from make3d.sim.synth import TEXTURE_PREFIX, _sweep_stale_textures

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    dead = tmp_path / f"{TEXTURE_PREFIX}999999999-abc"     # no such process
    alive = tmp_path / f"{TEXTURE_PREFIX}{os.getpid()}-def"
    other = tmp_path / "make3d-texture-notes"
    for d in (dead, alive, other):
        d.mkdir()
        (d / "t.png").write_bytes(b"x")
    _sweep_stale_textures()
    assert not dead.exists() and alive.exists() and other.exists()
