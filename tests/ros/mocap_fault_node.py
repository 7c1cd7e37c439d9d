#!/usr/bin/env python3
"""The mocap node (dandelion.ros.mocap_node.MocapNode, unchanged) over the real mock connection wrapped in
dandelion.mocap.faults.FaultInjectingSource, taking faults on ~fault (std_msgs/String: "hide <body>",
"show <body>", "corrupt <body>", "disconnect"). The mock backend cannot drop a body or a connection itself."""
import rospy
from std_msgs.msg import String

from dandelion.mocap.faults import FaultInjectingSource
from dandelion.mocap.source import LibmotioncaptureSource
from dandelion.ros.mocap_node import MocapNode, load_config


def main():
    rospy.init_node("mocap_faulty")
    cfg = load_config()
    source = FaultInjectingSource(LibmotioncaptureSource(cfg.type, cfg.connect_options, cfg.description))

    def on_fault(msg):
        problem = source.command(msg.data)
        if problem:
            rospy.logwarn("mocap_faulty: %s", problem)
        else:
            rospy.loginfo("mocap_faulty: fault %r", msg.data)

    rospy.Subscriber("~fault", String, on_fault, queue_size=10)
    raise SystemExit(MocapNode(cfg, source).spin())


if __name__ == "__main__":
    main()
