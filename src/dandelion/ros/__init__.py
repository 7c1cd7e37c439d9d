"""rospy lives here and in nodes/: node classes, conversions, params.

Importing this package (every node does) keeps other packages' deprecation warnings out of the node's log.
"""
from dandelion import warning_filters as _warning_filters

_warning_filters.install()
