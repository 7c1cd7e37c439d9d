"""The rosbridge v2 protocol core of unity_bridge: no I/O, no rospy (docs/design.md "Layering"). Frames in -> ROS
actions through a RosGraph (graph.py) and frames out into each client's Outbox (outbox.py)."""
from .core import Bridge, ClientSession  # noqa: F401
from .graph import RosGraph  # noqa: F401
from .outbox import Outbox  # noqa: F401
