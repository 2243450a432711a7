"""What the bench scripts share: one line on stderr for a bad argument or input, no traceback."""

import argparse
import subprocess
import sys


def run(name, fn, *args, **kwargs):
    """Call ``fn``; a make3d error (bad data folder, model, photo) ends the script in one line.

    Exits 1 after printing ``NAME: error: MESSAGE`` on stderr; returns ``fn``'s result otherwise.
    """
    from make3d.errors import Make3DError

    try:
        return fn(*args, **kwargs)
    except Make3DError as exc:
        sys.exit(f"{name}: error: {exc}")
    except subprocess.CalledProcessError as exc:   # a measuring child said why on stderr
        sys.exit(f"{name}: error: a measuring run failed (exit {exc.returncode})")
    except KeyboardInterrupt:
        sys.exit(f"{name}: interrupted")


def at_least(minimum):
    """An argparse type: an int >= ``minimum``."""
    def parse(text):
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value
    parse.__name__ = f"int >= {minimum}"
    return parse
