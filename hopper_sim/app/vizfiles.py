"""The shipped viewer configurations, generated so their topic and frame names are conventions'.

* ``viz/hopper.foxglove.json``: a Foxglove layout -- the 3D view (the robot
  model from /robot_description, the frames, the markers, a grid on the
  ground, following base_link) and plots of speed vs desired speed, theta2 and
  the controller phase (the Foxglove server's plot channel, hopper_sim.ros.viz_node);
* ``viz/hopper.rviz``: an RViz2 config -- RobotModel (/robot_description,
  transient local), TF, the markers, a grid; fixed frame odom.

``python -m hopper_sim.app.vizfiles`` rewrites both; test_vizfiles checks the
shipped files are these.
"""
from __future__ import annotations

import json
import math
import sys
from pathlib import Path

from hopper_sim.model import conventions as cv

LAYOUT_FILE = "hopper.foxglove.json"
RVIZ_FILE = "hopper.rviz"


def _abs(topic: str) -> str:
    """A viewer subscribes by absolute name (a relative one resolves against its root)."""
    return "/" + topic.lstrip("/")


def _plot(title: str, fields: list[tuple[str, str]]) -> dict:
    chan = _abs(cv.FOXGLOVE_PLOT_CHANNEL)
    return {"title": title, "showLegend": True, "legendDisplay": "floating",
            "showXAxisLabels": True, "showYAxisLabels": True, "isSynced": True,
            "xAxisVal": "timestamp",
            "paths": [{"value": f"{chan}.{name}", "label": label, "enabled": True,
                       "timestampMethod": "receiveTime"} for name, label in fields]}


def foxglove_layout() -> dict:
    three_d = {
        "followMode": "follow-position", "followTf": cv.FRAME_BASE,
        # looking at the x-z plane of the motion from -y, a little from above
        "cameraState": {"distance": 4.0, "perspective": True, "phi": 80.0,
                        "thetaOffset": 0.0, "targetOffset": [0.0, 0.0, 0.0],
                        "target": [0.0, 0.0, 0.0], "targetOrientation": [0, 0, 0, 1],
                        "fovy": 45.0, "near": 0.01, "far": 1000.0},
        "scene": {"transforms": {"showLabel": True, "axisScale": 0.5}},
        "transforms": {}, "imageMode": {},
        "topics": {_abs(cv.TOPIC_MARKERS): {"visible": True}},
        "layers": {
            "grid": {"layerId": "foxglove.Grid", "instanceId": "grid", "label": "ground",
                     "visible": True, "frameId": cv.FRAME_ODOM, "size": 20, "divisions": 40,
                     "lineWidth": 1, "color": "#808080", "position": [0, 0, 0],
                     "rotation": [0, 0, 0], "order": 1},
            "urdf": {"layerId": "foxglove.Urdf", "instanceId": "urdf", "label": "hopper",
                     "visible": True, "sourceType": "topic",
                     "topic": _abs(cv.TOPIC_ROBOT_DESCRIPTION), "order": 2},
        },
    }
    panels = {
        "3D!hopper": three_d,
        "Plot!speed": _plot("speed x2' vs desired [m/s]", [("speed", "x2'"),
                                                           ("desired_speed", "desired")]),
        "Plot!theta2": _plot("body angle theta2 [rad]", [("theta2", "theta2")]),
        "Plot!phase": _plot("controller phase", [("phase", "phase")]),
    }
    layout = {"direction": "row", "splitPercentage": 60, "first": "3D!hopper",
              "second": {"direction": "column", "splitPercentage": 34, "first": "Plot!speed",
                         "second": {"direction": "column", "first": "Plot!theta2",
                                    "second": "Plot!phase"}}}
    return {"configById": panels, "globalVariables": {}, "userNodes": {},
            "playbackConfig": {"speed": 1.0}, "layout": layout}


def _qos(spec: dict) -> dict:
    return {"Depth": spec["depth"], "History Policy": "Keep Last",
            "Reliability Policy": spec["reliability"].replace("_", " ").title(),
            "Durability Policy": spec["durability"].replace("_", " ").title()}


def rviz_config() -> dict:
    displays = [
        {"Class": "rviz_default_plugins/Grid", "Name": "ground", "Enabled": True,
         "Plane": "XY", "Plane Cell Count": 40, "Cell Size": 0.5,
         "Reference Frame": cv.FRAME_ODOM, "Value": True},
        {"Class": "rviz_default_plugins/RobotModel", "Name": "hopper", "Enabled": True,
         "Description Source": "Topic",
         "Description Topic": {"Value": _abs(cv.TOPIC_ROBOT_DESCRIPTION),
                               **_qos(cv.QOS_LATCHED)},
         "TF Prefix": "", "Visual Enabled": True, "Collision Enabled": False, "Value": True},
        {"Class": "rviz_default_plugins/TF", "Name": "frames", "Enabled": True,
         "Show Names": True, "Show Axes": True, "Marker Scale": 0.5, "Value": True},
        {"Class": "rviz_default_plugins/MarkerArray", "Name": "markers", "Enabled": True,
         "Topic": {"Value": _abs(cv.TOPIC_MARKERS), **_qos(cv.QOS_MARKERS)},
         "Namespaces": {"hopper": True}, "Value": True},
    ]
    return {
        "Panels": [{"Class": "rviz_common/Displays", "Name": "Displays"},
                   {"Class": "rviz_common/Time", "Name": "Time"}],
        "Visualization Manager": {
            "Class": "", "Name": "root", "Enabled": True, "Value": True,
            "Displays": displays,
            "Global Options": {"Fixed Frame": cv.FRAME_ODOM, "Frame Rate": 30,
                               "Background Color": "48; 48; 48"},
            "Tools": [{"Class": "rviz_default_plugins/MoveCamera"},
                      {"Class": "rviz_default_plugins/Interact"}],
            "Views": {"Current": {
                # the x-z plane of the motion seen from -y (yaw -90 deg), following the body
                "Class": "rviz_default_plugins/Orbit", "Name": "Current View",
                "Target Frame": cv.FRAME_BASE, "Distance": 4.0, "Pitch": 0.1,
                "Yaw": round(1.5 * math.pi, 6), "Focal Point": {"X": 0, "Y": 0, "Z": 0},
                "Value": "Orbit (rviz_default_plugins)"}},
        },
        "Window Geometry": {"Width": 1200, "Height": 800},
    }


def texts() -> dict[str, str]:
    """File name -> content of the shipped viewer files."""
    import yaml
    return {LAYOUT_FILE: json.dumps(foxglove_layout(), indent=2, sort_keys=True) + "\n",
            RVIZ_FILE: "# RViz2 config of the hopper (generated: python -m "
                       "hopper_sim.app.vizfiles)\n" + yaml.safe_dump(rviz_config(),
                                                                     sort_keys=False)}


def write(root: Path) -> list[Path]:
    out = []
    root.mkdir(parents=True, exist_ok=True)
    for name, text in texts().items():
        (root / name).write_text(text)
        out.append(root / name)
    return out


if __name__ == "__main__":
    here = Path(__file__).resolve().parents[2] / "viz"
    for p in write(Path(sys.argv[1]) if len(sys.argv) > 1 else here):
        print(p)
