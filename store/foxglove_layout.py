"""The Foxglove layout shipped with sufia (layouts/sufia.json): endoscope video, 3D scene, tip-height,
jaw and joint plots, and the /rosout log, wired to the topics trial files carry.

``layout_for(topics)`` keeps only what a given file has: plot lines and 3D topics of absent topics
are dropped (a one-arm trial has no PSM2 lines), the image panel falls back from the video stream
to the perception frames, and a panel left with nothing to show is removed from the tree.
"""

from __future__ import annotations

import copy
import json
from importlib import resources
from typing import Any

ROSOUT = "/rosout"
IMAGE_FALLBACKS = ("/camera/video/compressed", "/camera/color/image_raw")


def shipped_layout() -> dict[str, Any]:
    return json.loads(resources.files("sufia.store").joinpath("layouts/sufia.json").read_text())


def topic_of(path: str) -> str:
    """The topic of a Foxglove message path (``/PSM1/jaw/measured_js.position[0]`` -> ``/PSM1/jaw/measured_js``)."""
    return path.split(".", 1)[0].split("{", 1)[0]


def named_topics(layout: dict[str, Any]) -> set[str]:
    """Every topic a layout refers to."""
    topics: set[str] = set()
    for config in layout["configById"].values():
        image = config.get("imageMode", {})
        topics.update(v for k, v in image.items() if k.endswith("Topic") and v)
        topics.update(topic_of(p["value"]) for p in config.get("paths", []))
        topics.update(config.get("topics", {}))
    if any(panel.startswith("RosOut!") for panel in layout["configById"]):
        topics.add(ROSOUT)
    return topics


def _prune(node: Any, keep: set[str]) -> Any:
    if isinstance(node, str):
        return node if node in keep else None
    first, second = _prune(node["first"], keep), _prune(node["second"], keep)
    if first is None or second is None:
        return first if second is None else second
    return {**node, "first": first, "second": second}


def layout_for(topics: set[str] | None) -> dict[str, Any]:
    """The shipped layout, reduced to the given topics (None: the whole layout)."""
    layout = shipped_layout()
    if topics is None:
        return layout
    layout = copy.deepcopy(layout)
    keep = set()
    for panel, config in layout["configById"].items():
        if "imageMode" in config:
            image = next((t for t in IMAGE_FALLBACKS if t in topics), None)
            if image is None:
                continue
            config["imageMode"]["imageTopic"] = image
            if config["imageMode"].get("calibrationTopic") not in topics:
                config["imageMode"].pop("calibrationTopic", None)
        if "paths" in config:
            config["paths"] = [p for p in config["paths"] if topic_of(p["value"]) in topics]
            if not config["paths"]:
                continue
        if "topics" in config:
            config["topics"] = {t: v for t, v in config["topics"].items() if t in topics}
        if panel.startswith("RosOut!") and ROSOUT not in topics:
            continue
        keep.add(panel)
    layout["configById"] = {k: v for k, v in layout["configById"].items() if k in keep}
    layout["layout"] = _prune(layout["layout"], keep)
    return layout
