"""Imported by the worker pool's fork server only, last of WORKER_PRELOAD (sufia/cli/workers.py).

The fork server dies with the process that started it (Linux PR_SET_PDEATHSIG), and each worker
with the fork server (workers._start_worker), so a SIGKILLed driver takes its running trials with
it at once: a resumed sweep would otherwise run them again.

Then the one-time work of a process's first trial that forked workers can share: plugin discovery
(the entry-point metadata scan of each kind), the JSON Schema of every JSON record channel and the
CDR serializers that rosbags generates per message type, each kept by its module, so a worker's
first trial finds them made (~0.5 CPU-s). Nothing here opens a file, a GL context or a thread.
"""

from __future__ import annotations

import sys

from sufia.llm.providers import PROVIDERS
from sufia.perception.base import PERCEPTION
from sufia.planner.sandbox_confine import die_with_parent
from sufia.records import JSON_TOPICS
from sufia.store.codecs import TYPESTORE, json_channel
from sufia.tasks.base import TASKS

# The message types the recorder writes (store/codecs.py, store/markers.py); their fields' types
# are generated with them.
RECORDED_ROS_TYPES = (
    "sensor_msgs/msg/JointState", "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/CompressedImage", "tf2_msgs/msg/TFMessage", "geometry_msgs/msg/PoseStamped",
    "visualization_msgs/msg/MarkerArray",
)


def warm_up() -> None:
    for registry in (TASKS, PERCEPTION, PROVIDERS):
        registry.entries()
    for record_class in JSON_TOPICS:
        json_channel(record_class)
    for typename in RECORDED_ROS_TYPES:
        TYPESTORE.get_msgdef(typename)


if sys.platform.startswith("linux"):
    die_with_parent()
warm_up()
