"""The Foxglove layout in deploy/foxglove/ame-layout.json, built from the bridge's topics.

``python -m services.foxglove.layout > deploy/foxglove/ame-layout.json`` writes it again;
a test keeps the file and this builder the same, so a renamed topic cannot leave the
layout pointing at nothing. The file is in the layout format Foxglove exports and imports
("Import from file..." in the layout menu): panel configs by id and a split tree.

Panels: the camera with the saliency heat image overlaid (and the pre-blended overlay
beside it, for viewers without overlays); the 3-D view following base_link with the
occupancy and attentiveness grids, the transforms and the force arrows; plots of |F|
(rendered and plain GPF) and of m under the robot; mode and status over time; the sim
events; the bridge's health.
"""

from __future__ import annotations

import json
import sys

from services.foxglove import convert as cv

STATS = cv.T_STATS


def _series(path: str, label: str, color: str) -> dict:
    return {
        "value": f"{STATS}.{path}",
        "enabled": True,
        "timestampMethod": "receiveTime",
        "label": label,
        "color": color,
    }


def panels() -> dict[str, dict]:
    return {
        "Image!camera": {
            "foxglovePanelTitle": "camera + saliency",
            "imageMode": {
                "imageTopic": cv.T_IMAGE,
                "calibrationTopic": cv.T_CALIB,
                "annotations": {cv.T_NOTICE: {"visible": True}},
                "overlayTopics": [
                    {
                        "id": "saliency",
                        "topic": cv.T_HEAT,
                        "visible": True,
                        "order": 1,
                        "opacity": 0.6,
                        "blendMode": "alpha",
                    }
                ],
            },
        },
        "Image!blended": {
            "foxglovePanelTitle": "saliency over its frame (pre-blended)",
            "imageMode": {"imageTopic": cv.T_OVERLAY},
        },
        "3D!world": {
            "foxglovePanelTitle": "maps, robot and force",
            "followTf": "base_link",
            "followMode": "follow-position",
            "cameraState": {
                "distance": 10.0,
                "perspective": True,
                "phi": 55.0,
                "thetaOffset": 0.0,
                "target": [0, 0, 0],
                "targetOffset": [0, 0, 0],
                "targetOrientation": [0, 0, 0, 1],
                "fovy": 45.0,
                "near": 0.05,
                "far": 500.0,
            },
            "scene": {},
            "transforms": {},
            "layers": {},
            "topics": {
                cv.T_OCCUPANCY: {
                    "visible": True,
                    "colorField": "occupancy",
                    "colorMode": "gradient",
                    "gradient": ["#ffffff00", "#202020ff"],
                    "minValue": 0,
                    "maxValue": 100,
                },
                cv.T_ATTENTIVENESS: {
                    "visible": True,
                    "colorField": "m",
                    "colorMode": "gradient",
                    "gradient": ["#ff800000", "#ff8000e6"],
                    "minValue": 0,
                    "maxValue": 1,
                },
                cv.T_FORCE: {"visible": True},
            },
        },
        "Plot!force": {
            "foxglovePanelTitle": "|F| (N)",
            "showLegend": True,
            "legendDisplay": "floating",
            "xAxisVal": "timestamp",
            "paths": [
                _series("force_n", "|F| rendered", "#ff8c00"),
                _series("force_gpf_n", "|F| plain GPF", "#4080ff"),
            ],
        },
        "Plot!m": {
            "foxglovePanelTitle": "m under the robot",
            "showLegend": True,
            "legendDisplay": "floating",
            "xAxisVal": "timestamp",
            "minYValue": 0,
            "maxYValue": 1,
            "paths": [
                _series("m", "m", "#ff8000"),
                _series("force_ratio", "|F| / |F_GPF|", "#808080"),
            ],
        },
        "StateTransitions!mode": {
            "foxglovePanelTitle": "mode and status",
            "paths": [
                {"value": f"{STATS}.mode", "timestampMethod": "receiveTime"},
                {"value": f"{STATS}.status", "timestampMethod": "receiveTime"},
            ],
        },
        "RosOut!events": {
            "foxglovePanelTitle": "sim events",
            "searchTerms": [],
            "minLogLevel": 1,
            "topicToRender": cv.T_EVENTS,
        },
        "RawMessages!health": {
            "foxglovePanelTitle": "bridge health",
            "topicPath": cv.T_HEALTH,
            "expansion": "all",
        },
    }


def _split(direction: str, first, second, percent: float) -> dict:
    return {"direction": direction, "first": first, "second": second, "splitPercentage": percent}


def build() -> dict:
    images = _split("column", "Image!camera", "Image!blended", 60)
    plots = _split(
        "row",
        _split("column", "Plot!force", "Plot!m", 50),
        _split(
            "column",
            "StateTransitions!mode",
            _split("column", "RosOut!events", "RawMessages!health", 60),
            40,
        ),
        60,
    )
    return {
        "configById": panels(),
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split("row", images, _split("column", "3D!world", plots, 60), 40),
    }


def topics_used(layout: dict) -> set[str]:
    """Every topic a panel of ``layout`` reads (for the drift test)."""
    found: set[str] = set()

    def walk(v):
        if isinstance(v, dict):
            for k, x in v.items():
                if k == "annotations" and isinstance(x, dict):
                    found.update(x)
                if k in (
                    "imageTopic",
                    "calibrationTopic",
                    "topic",
                    "topicToRender",
                    "topicPath",
                    "value",
                ) and isinstance(x, str):
                    found.add(x.split(".", 1)[0])
                elif k == "topics" and isinstance(x, dict):
                    found.update(x)
                walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)

    walk(layout["configById"])
    return found


def to_json(layout: dict) -> str:
    return json.dumps(layout, indent=2) + "\n"


if __name__ == "__main__":
    sys.stdout.write(to_json(build()))
