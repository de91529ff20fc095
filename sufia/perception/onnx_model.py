"""`onnx:PATH` and `learned`: object masks from an ONNX segmentation network.

The contract a model follows is docs/perception-onnx.md: one input, ``(1, 3, H, W)`` float32 RGB
scaled to [0, 1] (any H and W: the network is applied to the frame as recorded), and one
output, either per-class logits ``(1, C, H, W)`` float32 or a label map ``(1, H, W)`` /
``(H, W)`` integer, with the class ids of :data:`CLASS_IDS`. A class's pixels are split into
instances by connected components (pieces of a thin class a few pixels apart, the arc of a needle
cut by a jaw, are one instance); from each instance mask on, the pipeline is the one every module
shares (sufia.perception.pipeline).

Inference is onnxruntime on the CPU with one thread and sequential execution, so the same frame
gives the same masks bit for bit and a replay sees what the recording saw. onnxruntime is
imported when a model is first loaded, never when the CLI starts.
"""

from __future__ import annotations

import hashlib
from functools import cache
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from sufia.errors import UnknownName, UsageError
from sufia.perception.base import Detection, PerceptionModule
from sufia.perception.occlusion import object_masks
from sufia.perception.pipeline import detect_from_masks, normalise_object_name
from sufia.records import CameraFrame

# Class ids of the contract (docs/perception-onnx.md); 0 is everything else.
CLASS_IDS: dict[str, int] = {"background": 0, "needle": 1, "vessel": 2, "shunt": 3, "tube": 4}
OBJECT_CLASSES = tuple(name for name in CLASS_IDS if name != "background")
# Thin classes: their pieces are grouped into objects as the color module's are (occlusion.object_masks).
THIN_CLASSES = frozenset({"needle"})
# Fewer pixels than this is a speck, not an object. A whole needle covers 240+ pixels of a 512 x 512
# frame (one held in the jaws too); the shipped model's steady false positives, scattered pixels
# along the pad's edge, come to at most 84: 100 keeps the one and drops the other.
MIN_INSTANCE_PIXELS = {"needle": 100, "vessel": 40, "shunt": 40, "tube": 40}
ONNX_PREFIX = "onnx:"
SHIPPED_MODEL = Path(__file__).with_name("models") / "learned-needle.onnx"


class ModelContractError(UsageError):
    """An ONNX file that does not follow the documented input/output contract."""


def file_sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def rgb_input(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> the contract's (1, 3, H, W) float32 in [0, 1]."""
    return np.ascontiguousarray(rgb.transpose(2, 0, 1)[None], dtype=np.float32) / np.float32(255.0)


class SegmentationModel:
    """One ONNX file, loaded once: RGB image -> class id per pixel."""

    def __init__(self, path: Path, sha256: str):
        self.path = Path(path)
        self.sha256 = sha256
        try:
            import onnxruntime
        except ImportError:  # a runtime dependency; a broken install says so in one line
            raise UsageError("ONNX perception needs onnxruntime: pip install onnxruntime") from None
        options = onnxruntime.SessionOptions()
        # One thread, sequential: reductions in a fixed order, so replays are bit-exact.
        options.intra_op_num_threads = 1
        options.inter_op_num_threads = 1
        options.execution_mode = onnxruntime.ExecutionMode.ORT_SEQUENTIAL
        options.log_severity_level = 3
        try:
            self.session = onnxruntime.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # onnxruntime raises its own exception types for a bad file
            raise ModelContractError(f"ONNX model {str(self.path)!r} cannot be loaded: {str(exc).splitlines()[0]}") from None
        inputs, outputs = self.session.get_inputs(), self.session.get_outputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4 or inputs[0].type != "tensor(float)":
            described = [(i.name, i.shape, i.type) for i in inputs]
            raise ModelContractError(
                f"ONNX model {str(self.path)!r}: expected one float32 input (1, 3, H, W), got {described}")
        self.input_name = inputs[0].name
        self.output_name = outputs[0].name

    def labels(self, rgb: np.ndarray) -> np.ndarray:
        """(H, W) class ids (CLASS_IDS) of an RGB image."""
        (output,) = self.session.run([self.output_name], {self.input_name: rgb_input(rgb)})
        return self.label_map(np.asarray(output), rgb.shape[:2])

    def label_map(self, output: np.ndarray, size: tuple[int, int]) -> np.ndarray:
        if output.ndim == 4 and output.shape[0] == 1 and np.issubdtype(output.dtype, np.floating):
            labels = np.argmax(output[0], axis=0)
        elif output.ndim in (2, 3) and np.issubdtype(output.dtype, np.integer):
            labels = output.reshape(output.shape[-2:])
        else:
            raise ModelContractError(
                f"ONNX model {str(self.path)!r}: output {self.output_name!r} has shape {output.shape} {output.dtype}; "
                "expected (1, C, H, W) float logits or an (H, W) integer label map")
        if labels.shape != size:
            raise ModelContractError(
                f"ONNX model {str(self.path)!r}: output is {labels.shape[1]}x{labels.shape[0]} for a "
                f"{size[1]}x{size[0]} image; the contract's output has the input's size")
        return labels.astype(np.int32)


def load_model(path: str) -> SegmentationModel:
    """The model at ``path``, loaded once per process and content: a file rewritten in place
    (retrained weights) is loaded again, and its new sha256 is what a trial records."""
    if not Path(path).is_file():
        raise UsageError(f"ONNX model {path!r} not found")
    return _load_model(path, file_sha256(Path(path)))


@cache
def _load_model(path: str, sha256: str) -> SegmentationModel:
    return SegmentationModel(Path(path), sha256)


def instance_masks(labels: np.ndarray, object_class: str, frame: CameraFrame | None = None) -> list[np.ndarray]:
    """Boolean masks, one per instance of ``object_class`` in a class-id image."""
    class_pixels = (labels == CLASS_IDS[object_class]).astype(np.uint8)
    masks = object_masks(class_pixels, object_class in THIN_CLASSES, frame)
    return [mask for mask in masks if np.count_nonzero(mask) >= MIN_INSTANCE_PIXELS[object_class]]


class OnnxPerception(PerceptionModule):
    """A perception module around one ONNX segmentation model (``--perception onnx:PATH``)."""

    name: ClassVar[str] = "onnx"
    uses_ground_truth_masks = False

    def __init__(self, path: Path | str):
        self.model = load_model(str(Path(path).resolve()))

    @property
    def model_sha256(self) -> str:
        return self.model.sha256

    def provenance(self) -> dict[str, Any]:
        """What a trial header records about the weights, so a replay names them."""
        return {"perception_model": str(self.model.path), "perception_model_sha256": self.model.sha256}

    def detect(self, frame: CameraFrame, object_name: str) -> list[Detection]:
        wanted = normalise_object_name(object_name, OBJECT_CLASSES)
        if wanted not in OBJECT_CLASSES:
            raise UnknownName(f"object for the {self.name} perception module", object_name, list(OBJECT_CLASSES))
        labels = self.model.labels(frame.rgb)
        return detect_from_masks(frame, instance_masks(labels, wanted, frame), wanted)


class LearnedPerception(OnnxPerception):
    """`learned`: the needle/vessel/shunt/tube network shipped with sufia (docs/perception-onnx.md
    says how it was trained and how to train it again)."""

    name = "learned"

    def __init__(self) -> None:
        super().__init__(SHIPPED_MODEL)


def onnx_path(perception: str) -> Path | None:
    """The model path of an ``onnx:PATH`` perception name, else None."""
    if not perception.startswith(ONNX_PREFIX):
        return None
    path = perception[len(ONNX_PREFIX):]
    if not path:
        raise UsageError("--perception onnx:PATH needs a model path, e.g. onnx:needle.onnx")
    return Path(path)
