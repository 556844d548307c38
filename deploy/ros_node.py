"""The on-vehicle ROS1 node: thin wiring of :class:`twopoint.deploy.runtime.VisionRuntime`.

``python -m twopoint.deploy.ros_node _bundle:=<dir> _mode:=lanecost|follow _speed:=4.0``

Subscribes to the AutoRally topics the runtime reads (``/left_camera/image_color/compressed``,
``/imu/imu``, ``/wheelSpeeds``), runs a 40 Hz timer that calls ``VisionRuntime.step`` and publishes
``/<sender>/chassisCommand`` (autorally_msgs/chassisCommand). Every decision (features, detector,
watchdog, control) is in the runtime's callback API, which the tests exercise; this file only
converts messages. rospy, sensor_msgs and autorally_msgs come with a ROS install (and the AutoRally
workspace), not from PyPI: this is the only module that imports them, and the tests do not run it.
"""

from __future__ import annotations

import threading
from typing import Any

import cv2
import numpy as np

from twopoint.autorally import TOPIC_IMAGE_COMPRESSED, TOPIC_IMU, TOPIC_WHEELS, command_topic


def _stamp_ns(stamp: Any) -> int:
    return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)


def main() -> None:  # pragma: no cover - needs a ROS master
    import rospy
    from autorally_msgs.msg import chassisCommand, wheelSpeeds
    from sensor_msgs.msg import CompressedImage, Imu

    from twopoint.deploy.vehicle import runtime_from_bundle

    rospy.init_node("twopoint_runtime")
    runtime = runtime_from_bundle(
        rospy.get_param("~bundle"),
        rospy.get_param("~mode", "lanecost"),
        float(rospy.get_param("~speed", 4.0)),
        threads=int(rospy.get_param("~threads", 1)),
        detector_inline=False,  # on the car the detector runs on its own thread
    )
    lock = threading.Lock()  # callbacks and the timer run on rospy's threads
    sender = runtime.controller.name
    pub = rospy.Publisher(command_topic(sender), chassisCommand, queue_size=1)

    def on_image(msg: Any) -> None:
        bgr = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        if bgr is None:
            rospy.logwarn_throttle(5.0, f"{TOPIC_IMAGE_COMPRESSED}: undecodable frame")
            return
        rgb = np.ascontiguousarray(bgr[..., ::-1])
        now = rospy.Time.now()
        with lock:
            runtime.on_image(_stamp_ns(msg.header.stamp), rgb, _stamp_ns(now))

    def on_imu(msg: Any) -> None:
        with lock:
            runtime.on_imu(_stamp_ns(msg.header.stamp), float(msg.angular_velocity.z))

    def on_wheels(msg: Any) -> None:
        with lock:
            runtime.on_wheel_speeds(
                _stamp_ns(msg.header.stamp), msg.lfSpeed, msg.rfSpeed, msg.lbSpeed, msg.rbSpeed
            )

    def on_timer(event: Any) -> None:
        t_ns = _stamp_ns(rospy.Time.now())
        with lock:
            cmd = runtime.step(t_ns)
        out = chassisCommand()
        out.header.stamp = rospy.Time.now()
        out.header.frame_id = sender
        out.sender = sender
        out.steering, out.throttle, out.frontBrake = cmd.steering, cmd.throttle, cmd.front_brake
        pub.publish(out)

    rospy.Subscriber(TOPIC_IMAGE_COMPRESSED, CompressedImage, on_image, queue_size=1)
    rospy.Subscriber(TOPIC_IMU, Imu, on_imu, queue_size=50)
    rospy.Subscriber(TOPIC_WHEELS, wheelSpeeds, on_wheels, queue_size=10)
    rospy.Timer(rospy.Duration(runtime.dt_s), on_timer)
    rospy.on_shutdown(runtime.close)
    rospy.spin()


if __name__ == "__main__":  # pragma: no cover
    main()
