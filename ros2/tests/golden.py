"""Writes rosbags_golden.txt: CDR of fixed messages by rosbags (an independent CDR
implementation) and an XXH3-128 GID by xxhash, for ros2/tests/wire.rs.

    python ros2/tests/golden.py > ros2/tests/rosbags_golden.txt   # rosbags 0.11.9, xxhash
"""

import math

import numpy as np
import xxhash
from rosbags.typesys import Stores, get_typestore

ts = get_typestore(Stores.ROS2_JAZZY)
T = ts.types
Time, H = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
V, P, Q = T["geometry_msgs/msg/Vector3"], T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"]
q = Q(x=0.0, y=0.0, z=math.sin(0.35), w=math.cos(0.35))  # yaw 0.7
tw = T["geometry_msgs/msg/Twist"](linear=V(x=0.5, y=0.0, z=0.0), angular=V(x=0.0, y=0.0, z=-0.25))
msgs = {
    "twist": (tw, "geometry_msgs/msg/Twist"),
    "odometry": (T["nav_msgs/msg/Odometry"](
        header=H(stamp=Time(sec=12, nanosec=340000000), frame_id="a/odom"),
        child_frame_id="a/base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](position=P(x=1.5, y=-2.0, z=0.0), orientation=q),
            covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=tw, covariance=np.zeros(36))),
        "nav_msgs/msg/Odometry"),
    "tf": (T["tf2_msgs/msg/TFMessage"](transforms=[T["geometry_msgs/msg/TransformStamped"](
        header=H(stamp=Time(sec=1, nanosec=5), frame_id="odom"), child_frame_id="base",
        transform=T["geometry_msgs/msg/Transform"](translation=V(x=1.0, y=2.0, z=0.0), rotation=q))]),
        "tf2_msgs/msg/TFMessage"),
    "scan": (T["sensor_msgs/msg/LaserScan"](
        header=H(stamp=Time(sec=3, nanosec=0), frame_id="a/lidar"), angle_min=-0.5, angle_max=0.5,
        angle_increment=0.5, time_increment=0.0, scan_time=0.05, range_min=0.05, range_max=10.0,
        ranges=np.array([1.25, math.inf, -math.inf], dtype=np.float32),
        intensities=np.array([], dtype=np.float32)), "sensor_msgs/msg/LaserScan"),
    "clock": (T["rosgraph_msgs/msg/Clock"](clock=Time(sec=7, nanosec=250000000)), "rosgraph_msgs/msg/Clock"),
}
for name, (m, t) in msgs.items():
    print(name, bytes(ts.serialize_cdr(m, t)).hex())
token = ("@ros2_lv/0/1234/0/7/MP/%/%/fleetsim/%robot1%odom/nav_msgs::msg::dds_::Odometry_/"
         + ts.hash_rihs01("nav_msgs/msg/Odometry") + "/:2:,10:,:,:,,")
print("gid", xxhash.xxh3_128_intdigest(token.encode()).to_bytes(16, "little").hex())
