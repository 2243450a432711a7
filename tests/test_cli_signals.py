"""What Ctrl-C, SIGTERM and SIGKILL leave behind, and usage errors in one line."""

import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import time

import pytest

from make3d.cli.main import cli
from make3d.cli.outputs import STAGING_PREFIX, Staging, sweep_stale_staging

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _photos(folder, n):
    folder.mkdir()
    for i in range(n):
        shutil.copy(EXAMPLES / "indoor_coffee.jpg", folder / f"p{i}.jpg")
    return sorted(str(p) for p in folder.iterdir())


def _interrupt(cmd, sig, after_s, cwd):
    """Start ``make3d CMD`` in its own process group, signal the group, return (code, stderr)."""
    proc = subprocess.Popen([sys.executable, "-m", "make3d", *cmd], cwd=cwd,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    time.sleep(after_s)
    os.killpg(proc.pid, sig)
    out, err = proc.communicate(timeout=60)
    return proc.returncode, err


def _leftovers(folder):
    return [n for n in os.listdir(folder) if n.startswith(".")] if folder.exists() else []


@pytest.mark.slow
@pytest.mark.parametrize("sig, code, word", [(signal.SIGINT, 130, "interrupted"),
                                             (signal.SIGTERM, 143, "terminated")])
def test_a_signal_stops_a_parallel_batch_cleanly(tmp_path, sig, code, word):
    photos = _photos(tmp_path / "in", 30)
    out = tmp_path / "out"
    rc, err = _interrupt(["depth", *photos, "--out", str(out), "-j", "2"], sig, 2.5, tmp_path)
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("depth [")]
    assert rc == code and lines[-1] == f"make3d: {word}", err
    assert "Traceback" not in err
    assert _leftovers(out) == []                     # no staging folder, no .part file
    if out.exists():                                  # every photo's set is whole, or absent
        names = os.listdir(out)
        for stem in {n.split(".")[0] for n in names}:
            assert len([n for n in names if n.startswith(stem + ".")]) == 4, names
    before = sorted(os.listdir(out)) if out.exists() else []
    time.sleep(2.5)                                   # the workers were stopped, not orphaned
    assert (sorted(os.listdir(out)) if out.exists() else []) == before


def test_the_next_run_sweeps_a_killed_runs_staging_folder(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()                                        # a pid that no longer runs
    stale = tmp_path / f"{STAGING_PREFIX}{dead.pid}-abc.tmp"
    live = tmp_path / f"{STAGING_PREFIX}{os.getpid()}-def.tmp"
    other = tmp_path / ".make3d-notes.tmp"
    for d in (stale, live, other):
        d.mkdir()
        (d / "x.part").write_text("half")
    sweep_stale_staging(tmp_path)
    assert not stale.exists() and live.exists() and other.exists()
    with Staging() as stage:                           # a run writing there sweeps too
        Path(stage.path(tmp_path / "a.txt")).write_text("a")
    assert (tmp_path / "a.txt").read_text() == "a"


def test_a_failed_set_leaves_no_empty_out_folder(tmp_path):
    out = tmp_path / "new" / "deeper"
    with pytest.raises(RuntimeError):
        with Staging() as stage:
            Path(stage.path(out / "a.txt")).write_text("a")
            raise RuntimeError("interrupted")
    assert not (tmp_path / "new").exists()


def test_an_in_process_run_keeps_the_callers_sigterm_handler(runner):
    def mine(signum, frame):
        pass

    old = signal.signal(signal.SIGTERM, mine)
    try:
        assert runner.invoke(cli, ["depth", "--help"]).exit_code == 0
        assert signal.getsignal(signal.SIGTERM) is mine
    finally:
        signal.signal(signal.SIGTERM, old)


@pytest.mark.parametrize("args, words", [
    (["depth", "--out"], "requires an argument"),
    (["synth", "outdoor", "--size", "10x10", "--out", "x"], "at least 16 pixels"),
    (["stereo", "a.png", "b.png"], "calibration missing"),
])
def test_usage_errors_are_one_line(runner, args, words):
    r = runner.invoke(cli, args)
    assert r.exit_code == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("make3d: error:") and words in lines[0]


def test_a_worker_leaving_on_sigterm_ignores_the_next_one():
    # killpg's SIGTERM and then the pool's own reach a worker one after the other: the second
    # must not cut short the clean-up the first started (a staging folder was left behind)
    from make3d.workers import _exit_cleanly

    old = signal.signal(signal.SIGTERM, _exit_cleanly)
    try:
        with pytest.raises(SystemExit):
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(1.0)                           # the handler runs at the next bytecode
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, old)
