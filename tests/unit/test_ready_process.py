"""ReadyProcess: a helper child that goes on printing after it is ready must never block on a full pipe."""
import sys

from dandelion.testing.processes import ReadyProcess

# Far more than a pipe holds (64 KiB on Linux), printed after the ready line, then a clean exit.
CHATTY = "import sys\nprint('ready', flush=True)\nfor i in range(20000): print('x' * 60, i)\nsys.exit(0)\n"


def test_a_child_that_prints_on_after_ready_runs_to_its_end():
    p = ReadyProcess([sys.executable, "-c", CHATTY], "chatty", "ready")
    try:
        assert p.lines == ["ready\n"]
        assert p.proc.wait(timeout=30) == 0
        assert "19999" in p.output()
    finally:
        p.stop()


def test_a_child_with_no_ready_text_is_drained_from_the_start():
    p = ReadyProcess([sys.executable, "-c", CHATTY], "chatty", None)
    try:
        assert p.lines == []
        assert p.proc.wait(timeout=30) == 0
    finally:
        p.stop()
