# AutoRally left camera extrinsics: the camera BODY frame (x forward, y left, z up) in base_link.
# translation in metres; rpy in degrees, tf2 fixed-axis convention R = Rz(yaw) Ry(pitch) Rx(roll);
# positive pitch looks down. The optical frame (z forward, x right, y down) follows from it.
# Intrinsics are not here: they come from the bag's /left_camera/camera_info.
frame_id: left_camera
translation_m: [0.127, 0.0, 0.216]
rpy_deg: [0.0, 8.0, 0.0]
