"""`make3d depth` end to end with the shipped model, and every kind of bad input."""

import json
import os
from pathlib import Path
import struct
import zlib

import numpy as np
import pytest
from PIL import Image

from make3d.cli.main import cli

OUTS = ("scene.depth.npy", "scene.depth.png", "scene.preview.png", "scene.planes.npz")


def test_depth_writes_all_outputs(runner, photo_path, tmp_path):
    out = tmp_path / "out"
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    for name in OUTS:
        assert (out / name).is_file()
    d = np.load(out / "scene.depth.npy")
    assert d.dtype == np.float32 and d.shape == (144, 192)
    assert np.isfinite(d).mean() > 0.9 and np.nanmin(d) > 0
    png = np.asarray(Image.open(out / "scene.depth.png"))
    assert png.dtype == np.uint16
    below = np.isfinite(d) & (d < 65.5)  # the 16-bit PNG saturates at 65.535 m
    np.testing.assert_allclose(png[below] / 1000.0, d[below], atol=1e-3)
    assert (png[np.isfinite(d) & (d >= 65.535)] == 65535).all()
    line = json.loads(r.stdout.strip().splitlines()[-1])
    assert line["focal_source"] == "default-fov"
    assert line["min_m"] <= line["median_m"] <= line["max_m"]
    assert line["pointwise_blend"] == 0.5       # the shipped model's point-wise MRF took part
    from make3d.io.depthmaps import read_planes
    planes = read_planes(out / "scene.planes.npz")
    assert planes.alpha.shape[0] == planes.labels.max() + 1


def test_depth_same_seed_same_output(runner, photo_path, tmp_path):
    for sub in ("a", "b"):
        r = runner.invoke(cli, ["--seed", "3", "depth", str(photo_path), "--out",
                                str(tmp_path / sub), "--no-preview"])
        assert r.exit_code == 0, r.output
    a = np.load(tmp_path / "a" / "scene.depth.npy")
    b = np.load(tmp_path / "b" / "scene.depth.npy")
    np.testing.assert_array_equal(a, b)


def test_existing_outputs_kept_unless_overwrite(runner, photo_path, tmp_path):
    out = tmp_path / "o"
    assert runner.invoke(cli, ["depth", str(photo_path), "--out", str(out)]).exit_code == 0
    stamp = os.stat(out / "scene.depth.npy").st_mtime_ns
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out)])
    assert r.exit_code == 0 and "skipped" in r.stderr
    assert os.stat(out / "scene.depth.npy").st_mtime_ns == stamp
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out), "--overwrite"])
    assert r.exit_code == 0
    assert os.stat(out / "scene.depth.npy").st_mtime_ns != stamp


def test_focal_override_is_reported(runner, photo_path, tmp_path):
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path), "--json",
                            "--focal-px", "250", "--no-preview"])
    assert r.exit_code == 0, r.output
    line = json.loads(r.stdout.strip().splitlines()[-1])
    assert line["focal_px"] == 250 and line["focal_source"] == "--focal-px"


def test_paths_from_stdin(runner, photo_path, tmp_path):
    r = runner.invoke(cli, ["depth", "-", "--out", str(tmp_path / "s"), "--json",
                            "--no-preview"], input=f"{photo_path}\n")
    assert r.exit_code == 0, r.output
    assert (tmp_path / "s" / "scene.depth.npy").is_file()


def _png_header_only(path, width, height):
    """A PNG whose IHDR claims width x height, with no pixel data worth decoding."""
    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(
            ">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", width, height, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IEND", b""))


def _bad_inputs(tmp_path):
    bad = {}
    bad["empty.jpg"] = b""
    bad["text.png"] = b"this is not an image\n" * 10
    good = tmp_path / "g.jpg"
    Image.fromarray(np.full((64, 64, 3), 128, np.uint8)).save(good)
    bad["truncated.jpg"] = good.read_bytes()[:300]
    paths = []
    for name, data in bad.items():
        p = tmp_path / name
        p.write_bytes(data)
        paths.append(p)
    tiny = tmp_path / "tiny.png"
    Image.new("RGB", (1, 1)).save(tiny)
    huge = tmp_path / "huge.png"
    _png_header_only(huge, 30000, 30000)
    return paths + [tiny, huge]


def test_bad_inputs_one_line_each_and_batch_goes_on(runner, photo_path, tmp_path):
    bad = _bad_inputs(tmp_path)
    out = tmp_path / "out"
    r = runner.invoke(cli, ["depth", *map(str, bad), str(photo_path), "--out", str(out),
                            "--no-preview"])
    assert r.exit_code == 1
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("make3d: error:")]
    assert len(errors) == len(bad)
    for p, line in zip(bad, errors):
        assert p.name in line
    assert "Traceback" not in r.output
    # the good photo was still done, and no partial output exists for the bad ones
    assert (out / "scene.depth.npy").is_file()
    produced = sorted(f.name for f in out.iterdir())
    assert all(name.startswith("scene.") for name in produced), produced


def test_missing_input_file(runner, tmp_path):
    r = runner.invoke(cli, ["depth", str(tmp_path / "nope.jpg"), "--out", str(tmp_path)])
    assert r.exit_code == 1 and "nope.jpg" in r.stderr and "Traceback" not in r.output


def test_unwritable_output_folder_is_usage_error(runner, photo_path, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(blocker / "sub")])
    assert r.exit_code == 2 and "--out" in r.stderr


def test_read_only_output_folder(runner, photo_path, tmp_path, monkeypatch):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    real = os.access  # root writes anywhere, so ask os.access as a normal user would be told
    monkeypatch.setattr(os, "access", lambda path, mode: real(path, mode) and not (
        str(path) == str(ro) and mode & os.W_OK))
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(ro)])
    assert r.exit_code == 2 and "not writable" in r.stderr
    assert list(ro.iterdir()) == []


def test_a_full_disk_is_one_line_naming_the_output(runner, photo_path, tmp_path,
                                                    monkeypatch):
    import errno

    real = os.fsync
    calls = []

    def fsync(fd):   # the third file written finds the disk full
        calls.append(fd)
        if len(calls) == 3:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(fd)
    monkeypatch.setattr("make3d.io.atomic.os.fsync", fsync)
    out = tmp_path / "out"
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out)])
    assert r.exit_code == 1, r.output
    line, = r.stderr.strip().splitlines()
    assert "No space left on device" in line and "this is a bug" not in line
    # the message names the output, not the hidden staging folder
    assert f"cannot write {out}{os.sep}scene." in line and ".tmp" not in line
    assert not out.exists() or list(out.iterdir()) == []


def test_corrupt_model_file(runner, photo_path, tmp_path):
    m = tmp_path / "broken.npz"
    m.write_bytes(b"PK\x03\x04 definitely not a model")
    r = runner.invoke(cli, ["depth", str(photo_path), "--model", str(m), "--out", str(tmp_path)])
    assert r.exit_code == 1
    assert "broken.npz" in r.stderr and "Traceback" not in r.output
    assert not (tmp_path / "scene.depth.npy").exists()


def test_usage_errors_exit_2(runner, photo_path):
    assert runner.invoke(cli, ["depth"]).exit_code == 2
    assert runner.invoke(cli, ["depth", str(photo_path), "--method", "magic"]).exit_code == 2
    assert runner.invoke(cli, ["depth", str(photo_path), "--focal-px", "-3"]).exit_code == 2
    assert runner.invoke(cli, ["depth", str(photo_path), "--focal-px", "inf"]).exit_code == 2
    r = runner.invoke(cli, ["depth", str(photo_path), "--model", str(photo_path) + ".nope.npz"])
    assert r.exit_code == 2 and "does not exist" in r.stderr


def test_help_and_version(runner):
    r = runner.invoke(cli, ["--help"])
    assert r.exit_code == 0 and "depth" in r.output and "train" in r.output
    assert runner.invoke(cli, ["--version"]).exit_code == 0


# ------------------------------------------------------------------ existing and clashing outputs

def test_partial_outputs_are_kept_without_overwrite(runner, photo_path, tmp_path):
    """A photo any of whose outputs exists is skipped, naming one; nothing is replaced."""
    out = tmp_path / "o"
    args = ["depth", str(photo_path), "--out", str(out)]
    assert runner.invoke(cli, args + ["--no-preview"]).exit_code == 0
    (out / "scene.planes.npz").unlink()
    stamp = os.stat(out / "scene.depth.npy").st_mtime_ns
    r = runner.invoke(cli, args)
    assert r.exit_code == 0 and "skipped" in r.stderr and "scene.depth" in r.stderr, r.output
    assert os.stat(out / "scene.depth.npy").st_mtime_ns == stamp
    assert sorted(f.name for f in out.iterdir()) == ["scene.depth.npy", "scene.depth.png"]


def test_overwrite_removes_the_old_runs_other_outputs(runner, photo_path, tmp_path):
    out = tmp_path / "o"
    assert runner.invoke(cli, ["depth", str(photo_path), "--out", str(out)]).exit_code == 0
    (out / "scene.notes.txt").write_text("mine")      # not a make3d name: kept
    (out / "other.preview.png").write_bytes(b"x")     # another input's: kept
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out), "--overwrite",
                            "--no-preview", "--method", "point-laplacian"])
    assert r.exit_code == 0, r.output
    assert sorted(f.name for f in out.iterdir()) == [
        "other.preview.png", "scene.depth.npy", "scene.depth.png", "scene.notes.txt"]


@pytest.mark.parametrize("overwrite", [False, True])
def test_inputs_with_the_same_output_names(runner, photo_path, tmp_path, overwrite):
    """The first input keeps the name; a later one fails naming both, the batch goes on."""
    for sub in ("a", "b"):
        (tmp_path / sub).mkdir()
    a, b = tmp_path / "a" / "x.png", tmp_path / "b" / "x.png"
    a.write_bytes(photo_path.read_bytes())
    Image.fromarray(np.asarray(Image.open(photo_path))[:, ::-1]).save(b)
    c = tmp_path / "b" / "c.png"
    c.write_bytes(photo_path.read_bytes())
    out = tmp_path / "o"
    r = runner.invoke(cli, ["depth", str(a), str(b), str(c), "--out", str(out), "--json",
                            "--no-preview"] + (["--overwrite"] if overwrite else []))
    assert r.exit_code == 1, r.output
    errors = [ln for ln in r.stderr.splitlines() if ln.startswith("make3d: error:")]
    assert len(errors) == 1 and str(a) in errors[0] and str(b) in errors[0]
    assert "--out" in errors[0] and "rename" in errors[0]
    first, second, third = (json.loads(ln) for ln in r.stdout.splitlines())
    assert "outputs" in first and "error" in second and "outputs" in third
    assert (out / "c.depth.npy").is_file()
    # beside the inputs, x.jpg and x.png of one folder clash the same way
    d = tmp_path / "a" / "x.jpg"
    Image.open(photo_path).convert("RGB").save(d)
    r = runner.invoke(cli, ["depth", str(d), str(a), "--no-preview", "--overwrite"])
    assert r.exit_code == 1 and str(d) in r.stderr and "also the output of" in r.stderr


def test_a_failed_run_leaves_no_output_folder(runner, photo_path, tmp_path):
    m = tmp_path / "broken.npz"
    m.write_bytes(b"PK\x03\x04 definitely not a model")
    out = tmp_path / "new" / "out"
    r = runner.invoke(cli, ["depth", str(photo_path), "--model", str(m), "--out", str(out)])
    assert r.exit_code == 1 and not (tmp_path / "new").exists()
    empty = tmp_path / "empty.jpg"
    empty.write_bytes(b"")
    r = runner.invoke(cli, ["depth", str(empty), "--out", str(out)])
    assert r.exit_code == 1 and not (tmp_path / "new").exists()


def test_point_method_needs_a_pointwise_model(runner, photo_path, tmp_path):
    """Checked once, up front (a usage error), not once per photo of the batch."""
    from make3d.io.models import load_model, save_model

    m = load_model()
    m.pointwise = None
    save_model(tmp_path / "plane-only.npz", m)
    r = runner.invoke(cli, ["depth", str(photo_path), str(photo_path), "--model",
                            str(tmp_path / "plane-only.npz"), "--method", "point-laplacian",
                            "--out", str(tmp_path / "o")])
    assert r.exit_code == 2, r.output
    err = r.stderr.strip().splitlines()
    assert len(err) == 1 and "plane-only.npz" in err[0] and "Traceback" not in r.output
    assert not (tmp_path / "o").exists()


def test_help_states_the_default_field_of_view(runner):
    from make3d.core.camera import DEFAULT_FOV_DEG

    r = runner.invoke(cli, ["depth", "--help"])
    assert f"{DEFAULT_FOV_DEG:g} degrees" in " ".join(r.output.split())


def test_paths_from_stdin_keep_their_spaces(runner, photo_path, tmp_path, monkeypatch):
    """Regression: stdin lines were stripped, so " lead .png" became "lead .png"."""
    import shutil

    monkeypatch.chdir(tmp_path)
    shutil.copy(photo_path, " lead .png")
    r = runner.invoke(cli, ["depth", "-", "--out", "s", "--no-preview", "--method",
                            "point-gaussian"], input="\n lead .png\r\n  \n")
    assert r.exit_code == 0, r.output
    assert sorted(os.listdir("s")) == [" lead .depth.npy", " lead .depth.png"]


def test_outputs_written_meanwhile_by_another_run_are_kept(runner, photo_path, tmp_path,
                                                         monkeypatch):
    """Regression: two runs into one --out at once mixed their files. An output that appears
    after the skip check is not replaced; the photo is skipped, none of its new files stays."""
    import make3d.io.depthmaps as depthmaps

    out = tmp_path / "o"
    real = depthmaps.write_depth_png

    def and_another_run(path, depth):  # the other run commits while this one writes
        real(path, depth)
        (out / "scene.depth.png").write_bytes(b"the other run's")

    monkeypatch.setattr(depthmaps, "write_depth_png", and_another_run)
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out), "--json"])
    assert r.exit_code == 0, r.output
    assert "skipped" in r.stderr and "scene.depth.png was written meanwhile" in r.stderr
    assert json.loads(r.stdout)["skipped"] is True
    assert os.listdir(out) == ["scene.depth.png"]   # no file of this run, no staging folder
    assert (out / "scene.depth.png").read_bytes() == b"the other run's"
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(out), "--overwrite"])
    assert r.exit_code == 0, r.output   # --overwrite still replaces
    assert sorted(os.listdir(out)) == sorted(OUTS)
    assert (out / "scene.depth.png").read_bytes() != b"the other run's"


def _stage_two(folder, meanwhile=lambda: None, **kw):
    """Stage ``a.txt`` and ``b.txt`` in ``folder``; ``meanwhile()`` runs just before the commit."""
    from make3d.cli.outputs import Staging

    with Staging(**kw) as stage:
        stage.path(folder / "a.txt").write_text("new a")
        stage.path(folder / "b.txt").write_text("new b")
        meanwhile()
    return stage


@pytest.mark.parametrize("links", [True, False])
def test_staging_never_replaces_a_file_without_overwrite(tmp_path, monkeypatch, links):
    """The set goes in all or nothing: ``a.txt`` (placed first) is taken back when ``b.txt``
    turns out to exist; where the file system has no hard links, files are copied."""
    import errno

    from make3d.cli.outputs import WrittenMeanwhile

    if not links:
        def no_links(src, dst):
            raise OSError(errno.EPERM, "Operation not permitted", str(src), None, str(dst))
        monkeypatch.setattr(os, "link", no_links)
    with pytest.raises(WrittenMeanwhile, match="b.txt was written meanwhile") as info:
        _stage_two(tmp_path, lambda: (tmp_path / "b.txt").write_text("other b"))
    assert info.value.path == tmp_path / "b.txt"
    assert sorted(os.listdir(tmp_path)) == ["b.txt"]
    assert (tmp_path / "b.txt").read_text() == "other b"
    (tmp_path / "b.txt").unlink()

    def family_file():  # one of the input's outputs that this set does not write
        (tmp_path / "c.txt").write_text("other c")

    with pytest.raises(WrittenMeanwhile, match="c.txt"):
        _stage_two(tmp_path, family_file, family=[tmp_path / "c.txt"])
    assert sorted(os.listdir(tmp_path)) == ["c.txt"]
    stage = _stage_two(tmp_path)
    assert [p.name for p in stage.written] == ["a.txt", "b.txt"]
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "b.txt", "c.txt"]
    assert (tmp_path / "a.txt").read_text() == "new a"
    _stage_two(tmp_path, lambda: (tmp_path / "b.txt").write_text("other b"), overwrite=True)
    assert (tmp_path / "b.txt").read_text() == "new b"   # --overwrite still replaces


@pytest.mark.parametrize("fails", ["move-aside", "place"])
def test_overwrite_replaces_the_set_whole_or_not_at_all(tmp_path, monkeypatch, fails):
    """With --overwrite a file that cannot be replaced (e.g. immutable) leaves every old
    file of the set as it was, and the error names that file, not a staging path."""
    from make3d.cli import outputs
    from make3d.errors import FormatError

    (tmp_path / "a.txt").write_text("old a")
    (tmp_path / "b.txt").write_text("old b")
    real_rename, real_replace = os.rename, os.replace

    def rename(src, dst):       # b.txt cannot be moved (an immutable file)
        if fails == "move-aside" and Path(src) == tmp_path / "b.txt":
            raise PermissionError(1, "Operation not permitted", str(src))
        return real_rename(src, dst)

    def replace(src, dst):      # the new b.txt cannot be put in place (once)
        if fails == "place" and Path(dst) == tmp_path / "b.txt" and not failed:
            failed.append(dst)
            raise PermissionError(1, "Operation not permitted", str(src), None, str(dst))
        return real_replace(src, dst)

    failed = []

    monkeypatch.setattr(outputs.os, "rename", rename)
    monkeypatch.setattr(outputs.os, "replace", replace)
    with pytest.raises(FormatError, match=r"^cannot write .*b\.txt: Operation not permitted"
                       ) as info:
        _stage_two(tmp_path, overwrite=True)
    assert ".make3d-" not in str(info.value)
    assert sorted(os.listdir(tmp_path)) == ["a.txt", "b.txt"]     # no staging folder left
    assert (tmp_path / "a.txt").read_text() == "old a"
    assert (tmp_path / "b.txt").read_text() == "old b"
    monkeypatch.undo()
    _stage_two(tmp_path, overwrite=True)
    assert [(tmp_path / n).read_text() for n in ("a.txt", "b.txt")] == ["new a", "new b"]


def test_featureless_photo_gets_a_warning(runner, photo_path, tmp_path):
    from make3d.io.images import write_image

    grey = tmp_path / "grey.png"
    write_image(grey, np.full((120, 160, 3), 0.5, np.float32))
    r = runner.invoke(cli, ["depth", str(grey), "--out", str(tmp_path / "o")])
    assert r.exit_code == 0 and "warning" in r.stderr and "featureless" in r.stderr
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path / "p")])
    assert r.exit_code == 0 and "warning" not in r.stderr



def test_unbuilt_kernels_are_one_line(runner, photo_path, tmp_path, monkeypatch):
    """A source checkout without its compiled kernels says how to build them."""
    import importlib

    from make3d.errors import KernelsNotBuilt, import_kernels

    with pytest.raises(KernelsNotBuilt, match="pip install -e"):
        import_kernels("_no_such_kernels")
    real = importlib.import_module

    def missing(name, *a, **k):
        if name == "make3d.cli.depth":
            import_kernels("_no_such_kernels")
        return real(name, *a, **k)

    monkeypatch.setattr(importlib, "import_module", missing)
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path / "o")])
    assert r.exit_code == 1 and r.stderr.count("\n") == 1 and "not built" in r.stderr
    assert "Traceback" not in r.stderr and not (tmp_path / "o").exists()


def test_focal_options_conflict_and_nan_are_usage_errors(runner, photo_path, tmp_path):
    for extra in (["--focal-px", "300", "--fov-deg", "50"], ["--fov-deg", "nan"]):
        r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path / "o"), *extra])
        assert r.exit_code == 2, r.output
        assert len(r.stderr.strip().splitlines()) == 1
    assert not (tmp_path / "o").exists()


def test_focal_override_beyond_any_photo_fails_that_photo(runner, photo_path, tmp_path):
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path / "o"),
                            "--focal-px", "1e-9"])
    assert r.exit_code == 1
    assert r.stderr.strip().splitlines() == [
        f"make3d: error: {photo_path}: --focal-px 1e-09 gives a 192x144 photo a field of view "
        f"of 180.00 deg along its long side; it must be within 1..179 (photos have 10..150)"]
    assert not (tmp_path / "o").exists()


def test_strip_photos_are_processed(runner, photo_path, tmp_path):
    # a 3000x16 strip has a working copy of 16 rows, not 3 (which crashed the line detector)
    img = Image.open(photo_path)
    for w, h in ((3000, 16), (16, 2000)):
        img.resize((w, h)).save(tmp_path / f"s{w}x{h}.png")
    r = runner.invoke(cli, ["depth", str(tmp_path / "s3000x16.png"), str(tmp_path / "s16x2000.png"),
                            "--out", str(tmp_path / "o"), "--no-preview", "--json"])
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in r.stdout.strip().splitlines()]
    assert [(x["width"], x["height"]) for x in lines] == [(3000, 16), (16, 2000)]
    assert np.load(tmp_path / "o" / "s16x2000.depth.npy").shape == (2000, 16)


def test_a_bug_fails_its_photo_in_one_line_and_the_batch_goes_on(runner, photo_path, tmp_path,
                                                                  monkeypatch):
    import make3d.core.depth as core_depth

    real = core_depth.estimate_depth
    seen = []

    def flaky(image, *args, **kwargs):
        seen.append(1)
        if len(seen) == 1:
            raise RuntimeError("boom\nsecond line")
        return real(image, *args, **kwargs)

    monkeypatch.setattr(core_depth, "estimate_depth", flaky)
    other = tmp_path / "other.png"
    Image.open(photo_path).save(other)
    r = runner.invoke(cli, ["depth", str(photo_path), str(other), "--out", str(tmp_path / "o"),
                            "--no-preview"])
    assert r.exit_code == 1
    err = [x for x in r.stderr.splitlines() if "error" in x]
    assert err == [f"make3d: error: [1/2] {photo_path}: internal error (RuntimeError: boom "
                   f"second line); this is a bug, please report it with the output of "
                   f"'make3d -vv'"]
    assert "Traceback" not in r.stderr
    assert (tmp_path / "o" / "other.depth.npy").is_file()
    assert not (tmp_path / "o" / "scene.depth.npy").exists()


def test_library_warnings_are_one_line(runner, tmp_path):
    tifffile = pytest.importorskip("tifffile")

    rng = np.random.default_rng(0)
    tifffile.imwrite(tmp_path / "f.tif", (rng.random((60, 80)) * 255).astype(np.float32))
    r = runner.invoke(cli, ["depth", str(tmp_path / "f.tif"), "--out", str(tmp_path / "o"),
                            "--no-preview"])
    assert r.exit_code == 0, r.output
    warn = [x for x in r.stderr.splitlines() if "floating-point" in x]
    assert len(warn) == 1 and warn[0].startswith("make3d: warning: ")
    assert "UserWarning" not in r.stderr


def test_library_log_warnings_read_as_the_commands_own():
    """A library's log warning prints as one ``make3d: warning:`` line; -v shows its module."""
    import logging

    from make3d.cli.main import _LogFormat

    record = logging.LogRecord("make3d.io.meshes", logging.WARNING, __file__, 1,
                               "%s is small;\n texturing anyway", ("a.jpg",), None)
    assert _LogFormat(0).format(record) == "make3d: warning: a.jpg is small; texturing anyway"
    assert _LogFormat(1).format(record).startswith("WARNING make3d.io.meshes: a.jpg")
    info = logging.LogRecord("make3d.core.l1", logging.INFO, __file__, 1, "ipm", (), None)
    assert _LogFormat(0).format(info) == "INFO make3d.core.l1: ipm"


def test_out_of_memory_names_the_photo(runner, photo_path, tmp_path, monkeypatch):
    import make3d.cli.depth as depth_cli

    def oom(*args, **kwargs):
        raise MemoryError()
    monkeypatch.setattr(depth_cli, "run_one", oom)
    r = runner.invoke(cli, ["depth", str(photo_path), "--out", str(tmp_path / "o"), "--json"])
    assert r.exit_code == 1
    line, = r.stderr.strip().splitlines()
    assert f"{photo_path}: out of memory" in line
    assert json.loads(r.stdout)["error"].startswith(f"{photo_path}: out of memory")


def test_a_link_beside_its_target_gets_outputs_of_its_own_name(runner, photo_path, tmp_path):
    """`make3d depth a.jpg link.jpg` skipped link.jpg as 'given twice' and wrote no link.*
    (audit 2026-12-22); the same file given twice is still done once."""
    link = tmp_path / "link.jpg"
    link.symlink_to(photo_path)
    out = tmp_path / "o"
    r = runner.invoke(cli, ["depth", str(photo_path), str(link), str(photo_path), "--out",
                            str(out), "--json"])
    assert r.exit_code == 0, r.output
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(OUTS + tuple(n.replace("scene.", "link.") for n in OUTS))
    assert "given twice" in r.stderr and r.stderr.count("given twice") == 1
