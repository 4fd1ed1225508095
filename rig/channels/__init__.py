"""The standard channels of a recording: a rig's samples and poses as ROS 2 messages (``sensor_msgs/Imu``,
``MagneticField``, ``tf2_msgs/TFMessage``) in CDR, written beside the raw reads as the stream runs or in batch, and
``imurig convert``'s conversions that compute them (a recording's rig and ports, its channels posed, the copy)."""
