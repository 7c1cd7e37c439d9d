"""dandelion.experiment: the paper's experiments (runners, metrics, tables, plots). Pure: no ROS module.

Importing the package registers the full-stack runner (``--stack ros``) next to the headless one by name
only; its code lives in dandelion.ros.square_stack and is imported when a ``ros`` stack is made."""
from dandelion.experiment.stacks import STACKS as _STACKS


def _ros_stack(*args, **kwargs):
    from dandelion.ros.square_stack import RosStack   # the ROS side; rospy only when it flies
    return RosStack(*args, **kwargs)


_STACKS["ros"] = _ros_stack
