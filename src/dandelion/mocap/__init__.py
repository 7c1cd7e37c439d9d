"""dandelion.mocap: motion capture through libmotioncapture (Vicon, OptiTrack, Qualisys, VRPN, mock).

frame: a frame of rigid bodies -> validated poses; config: the node's parameters, validated once;
source: the connection (libmotioncapture in a worker process), its errors and the reconnect backoff;
faults: a fault-injecting wrapper around any source, for tests. No module here imports rospy, and only
worker imports motioncapture (in the worker process). See docs/mocap.md.
"""
