"""rospy lives here and in nodes/: node classes, conversions, params.

Importing this package (every node does) keeps other packages' deprecation warnings out of the node's log
and makes the node's output line-buffered (a launch logged to a file or a pipe shows each line at once).
"""
from dandelion import output_streams as _output_streams
from dandelion import warning_filters as _warning_filters

_warning_filters.install()
_output_streams.line_buffer()
