"""twopoint.models.yolov2."""
