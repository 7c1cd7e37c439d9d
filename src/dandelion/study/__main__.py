"""`python -m dandelion.study`: the study CLI (dandelion.study.cli), with the ROS presenter for `run`."""
import sys

from dandelion.study.cli import main


def ros_presenter(haptics_config, sweeps):
    from dandelion.ros.study_presenter import RosPresenter   # rospy only there
    return RosPresenter(haptics_config, sweeps=sweeps)


sys.exit(main(ros_presenter=ros_presenter))
