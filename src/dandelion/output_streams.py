"""A node's stdout and stderr are line-buffered, wherever they go.

roslaunch hands a node with output="screen" its own stdout: a terminal when a person watches, but a file or
a pipe when a lab logs a session (``roslaunch ... | tee``) or a test reads the launch's output. Python
buffers a stream that is not a terminal in blocks of several kilobytes, so a node's log lines would then
appear minutes late, or only at exit. ``line_buffer`` makes every line go out as it is written.
"""
import sys


def line_buffer() -> None:
    for stream in (sys.stdout, sys.stderr):
        reconfigure = getattr(stream, "reconfigure", None)
        if reconfigure is not None:
            try:
                reconfigure(line_buffering=True)
            except (ValueError, OSError):   # a closed or detached stream: nothing to do
                pass
