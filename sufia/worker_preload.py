"""What a process that runs trials loads before its first one: the local pool's fork server
(sufia/cli/workers.py, sufia/cli/fork_server_preload.py) and each Ray worker of a sweep (its setup
hook, sufia/sweep/ray_executor.py).

``warm_up`` is a first trial's one-time work that workers can share: plugin discovery (the
entry-point metadata scan of each kind), the JSON Schema of every JSON record channel and the CDR
serializers that rosbags generates per message type, the installed versions a trial header
records, the built-in prompt template compiled (jinja2, ~10 ms) and Pillow's image plugins, each
kept by its module (~0.5 CPU-s).
"""

from __future__ import annotations

import importlib

# What a trial, a replay or a sweep cell imports, loaded once before the first (an entry that fails
# to import is skipped there and imported by the trial as usual). Only imports: nothing here may
# open files, GL contexts or threads that a forked worker would share.
TRIAL_MODULES = (
    "sufia.cli.trial_run", "sufia.sweep.execute", "sufia.runner", "sufia.replay.runner", "sufia.replay.cache",
    "sufia.store.store", "sufia.store.recorder", "sufia.store.reader", "sufia.store.index",
    "sufia.planner.loop", "sufia.planner.reference", "sufia.planner.sandbox_process",
    "sufia.sim.workspace", "sufia.llm.registry",
    "sufia.tasks.needle_lift", "sufia.tasks.needle_handover", "sufia.tasks.vessel_dilation", "sufia.tasks.shunt_insertion",
    "sufia.perception.sim_segmentation", "sufia.perception.needle", "sufia.perception.occlusion", "sufia.perception.color",
    "scipy.spatial.transform",  # the planner's box rotations (tasks/plan_text.py imports it on first use)
    "skimage.measure.fit",  # the needle fit's RANSAC: scipy.optimize and scipy.spatial, ~1 s of imports
    "PIL.Image",  # the endoscope video's JPEG encoder (store/video.py imports it when a frame is encoded)
    # Imported by a first trial after the modules above (found in a forked worker's sys.modules):
    "sufia.llm.prompt", "sufia.prompts",  # the prompt templates (jinja2), read when a trial's prompt is rendered
    "sufia.store.signing_policy",  # the recorder's ledger entry at finish
    "sqlalchemy.dialects.sqlite", "sqlite3",  # the store's own index (SQLAlchemy imports both at create_engine)
    "pyseccomp",  # the code sandbox's seccomp check (sandbox_confine.seccomp_status)
)

# The message types the recorder writes (store/codecs.py, store/markers.py); their fields' types
# are generated with them.
RECORDED_ROS_TYPES = (
    "sensor_msgs/msg/JointState", "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo",
    "sensor_msgs/msg/CompressedImage", "tf2_msgs/msg/TFMessage", "geometry_msgs/msg/PoseStamped",
    "visualization_msgs/msg/MarkerArray",
)


RASTERIZER_THREADS_ENV = "LP_NUM_THREADS"
"""llvmpipe's rasterizer threads (Mesa's software GL, the offscreen renderer here); one per CPU by default."""


def rasterizer_threads(cpus: int) -> str:
    """LP_NUM_THREADS for a process that runs trials on ``cpus`` CPUs of its own (a pool worker, a Ray
    task): 0 for one, so that the rendering thread rasterizes instead of handing tiles to a thread that
    waits for the core it holds itself (measured in-process: 0.59 CPU-s a trial with 0, 0.64-0.67
    with 2, 0.78-0.81 with 1 rasterizer thread); else one per CPU. The pixels are the same
    (bench/trial_bytes.py)."""
    return str(cpus) if cpus > 1 else "0"


def warm_up() -> None:
    from sufia.llm.prompt import _compiled, load_template
    from sufia.llm.providers import PROVIDERS
    from sufia.perception.base import PERCEPTION
    from sufia.records import JSON_TOPICS
    from sufia.store.codecs import TYPESTORE, json_channel
    from sufia.store.provenance import software_versions
    from sufia.tasks.base import TASKS

    for registry in (TASKS, PERCEPTION, PROVIDERS):
        registry.entries()
    for record_class in JSON_TOPICS:
        json_channel(record_class)
    for typename in RECORDED_ROS_TYPES:
        TYPESTORE.get_msgdef(typename)
    software_versions()
    _compiled(load_template().body)  # the template every trial of a default prompt renders
    try:
        from PIL import Image
    except ImportError:
        return
    Image.preinit()  # the JPEG plugin, which the endoscope video's first frame would import


def warm_process() -> None:
    """Import every trial module (one that fails to import is left to the trial), do the one-time work,
    and start this process's code sandbox server (a Ray worker's: it has no pool template to clone, and
    started here, the server's ~0.16 CPU-s of start-up is part of Ray's warm start, not of a first cell)."""
    for module in TRIAL_MODULES:
        try:
            importlib.import_module(module)
        except ImportError:
            continue
    warm_up()
    from sufia.planner.sandbox_server import fork_server

    fork_server()  # started, not waited for
