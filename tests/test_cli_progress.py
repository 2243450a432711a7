"""The stderr progress bar of long commands (make3d depth batches, make3d synth)."""

import io

from make3d.cli.progress import Progress


class FakeTTY(io.StringIO):
    def isatty(self):
        return True


def test_terminal_bar_redraws_in_place_and_keeps_messages():
    out = FakeTTY()
    bar = Progress(4, "depth", stream=out)
    bar.update(1)
    bar.write("a.jpg: error")
    bar.update(4)
    text = out.getvalue()
    assert text.count("\r") >= 3 and "\033[K" in text
    assert "a.jpg: error\n" in text
    assert " 4/4 " in text.splitlines()[-1] and text.endswith("\n")
    assert "[" + "#" * 24 + "]" in text


def test_log_stream_gets_few_whole_lines():
    out = io.StringIO()
    bar = Progress(1000, "synth", stream=out, interval=3600)
    for k in range(1, 1001):
        bar.update(k)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2  # the first and the last, nothing in between
    assert lines[-1].startswith("synth [" + "#" * 24 + "] 1000/1000")
    assert "\r" not in out.getvalue()


def test_disabled_bar_is_silent_but_messages_pass():
    out = io.StringIO()
    bar = Progress(3, "x", enabled=False, stream=out)
    bar.update(1)
    bar.write("hello")
    assert out.getvalue() == "hello\n"
    assert Progress(0, "empty", stream=out).enabled is False
