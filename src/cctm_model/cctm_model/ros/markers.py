"""visualization_msgs/MarkerArray of the arm: one LINE_STRIP for the backbone (namespace
``backbone``, id 0) and one per muscle centre-line (namespace ``muscles``, id = actuator
index), so that RViz / Foxglove replace them in place on every update."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

BACKBONE_WIDTH = 0.008  # line width [m]
MUSCLE_WIDTH = 0.012  # about a muscle's diameter scaled down [m]
BACKBONE_COLOR = (0.15, 0.15, 0.15, 1.0)
# Distinct, colour-blind-friendly muscle colours (Okabe-Ito), cycled for more muscles.
MUSCLE_COLORS = [
    (0.90, 0.62, 0.00, 1.0),
    (0.34, 0.71, 0.91, 1.0),
    (0.00, 0.62, 0.45, 1.0),
    (0.80, 0.47, 0.65, 1.0),
    (0.84, 0.37, 0.00, 1.0),
    (0.00, 0.45, 0.70, 1.0),
]


def line_strip(header: Header, ns: str, id_: int, points: np.ndarray, width: float, rgba) -> Marker:
    """A LINE_STRIP through ``points`` (k, 3) [m], in header.frame_id, identity pose."""
    m = Marker(header=header, ns=ns, id=int(id_), type=Marker.LINE_STRIP, action=Marker.ADD)
    m.pose.orientation.w = 1.0  # an all-zero quaternion is invalid for viewers
    m.scale.x = float(width)  # LINE_STRIP uses scale.x only: line width [m]
    m.color = ColorRGBA(r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3]))
    m.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in np.asarray(points, dtype=float)]
    m.frame_locked = False
    return m  # lifetime 0: kept until replaced


def arm_markers(header: Header, backbone: np.ndarray, centerlines: np.ndarray) -> MarkerArray:
    """backbone (num, 3) and centerlines (n, num, 3) positions [m] -> MarkerArray."""
    markers = [line_strip(header, "backbone", 0, backbone, BACKBONE_WIDTH, BACKBONE_COLOR)]
    for i, pts in enumerate(centerlines):
        markers.append(
            line_strip(header, "muscles", i, pts, MUSCLE_WIDTH, MUSCLE_COLORS[i % len(MUSCLE_COLORS)])
        )
    return MarkerArray(markers=markers)
