"""Viewer node paths of the preview's objects (relative to the visualizer's ``/meshcat`` root unless absolute).

Tests and the browser find objects by these names (``viewer.scene.getObjectByName("scan")``).
"""

LIDAR = "lidar"  # transform T_base_lidar; children are drawn in lidar coordinates
SCAN = "lidar/scan"
DETECTION_POINTS = "lidar/detection/points"
CENTROID = "lidar/detection/centroid"
BOLLARD = "lidar/bollard"
OCCUPANTS = "lidar/occupants"  # rope already on the bollard: eye_<k> (its returns), line_<k> (a rod)
LIDAR_TRIAD = "lidar/triad"
BASE_TRIAD = "base_triad"
QUAY = "quay"
EYE = "eye"
TCP_PATH = "tcp_path"
MESSAGE = "/Cameras/default/rotated/<object>/message"  # a panel riding on the camera

STILL_FRAGMENT = "still"  # the static page opened as page.html#still stays at the first frame (snapshots, tests)
