"""Training a small segmentation network on an exported data set, exported to ONNX.

``sufia perception train --data DIR --out needle.onnx`` (needs the ``train`` extra: torch).

The network (:class:`TinyUNet`) is a two-level U-Net, about 40 k parameters, fully
convolutional: it trains on crops of the recorded frames (the reduced resolution that keeps a step
cheap on two cores) and runs on whole frames, since a needle's wire is only a few pixels wide at
the camera's resolution and would vanish if the frame were scaled down. Crops are centred on an
object pixel most of the time (objects cover a few percent of a frame), and the loss weights
classes by how rare they are.

Validation holds out whole trials (a frame's neighbours in its own trial look almost the same),
and the final intersection over union per class is measured on the held-out frames at full size.

Determinism: one thread, ``torch.use_deterministic_algorithms``, every random draw from the seed;
the same data set, seed and options give the same weights on the same machine and torch build.
torch is imported inside these functions, never when the CLI starts.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sufia.errors import UsageError
from sufia.perception.dataset import load_frame_arrays, read_manifest
from sufia.perception.onnx_model import CLASS_IDS

CLASS_NAMES = tuple(sorted(CLASS_IDS, key=CLASS_IDS.__getitem__))


@dataclass(frozen=True)
class TrainOptions:
    steps: int = 600
    batch: int = 8
    crop: int = 96  # pixels; the network is fully convolutional, so inference runs on whole frames
    width: int = 12  # channels of the first level (the second has twice as many)
    learning_rate: float = 3e-3
    validation_fraction: float = 0.2  # of the trials, held out whole
    seed: int = 0
    object_crop_fraction: float = 0.8  # crops centred on an object pixel (the rest anywhere)


@dataclass
class TrainResult:
    options: TrainOptions
    train_frames: int
    validation_frames: int
    validation_trials: list[str]
    losses: list[float] = field(default_factory=list)  # mean loss of each tenth of the steps
    iou: dict[str, float | None] = field(default_factory=dict)
    parameters: int = 0
    onnx_sha256: str = ""

    def as_dict(self) -> dict[str, Any]:
        return {"options": asdict(self.options), "train_frames": self.train_frames,
                "validation_frames": self.validation_frames, "validation_trials": self.validation_trials,
                "losses": self.losses, "iou": self.iou, "parameters": self.parameters, "onnx_sha256": self.onnx_sha256}


def _require_torch():
    try:
        import torch
    except ImportError:
        raise UsageError("training needs torch: pip install 'sufia[train]'") from None
    return torch


def build_network(width: int, classes: int = len(CLASS_IDS)):
    """The TinyUNet: full-resolution features for thin wires, two downsamplings for context."""
    torch = _require_torch()
    nn, functional = torch.nn, torch.nn.functional

    def block(inputs: int, outputs: int, stride: int = 1):
        return nn.Sequential(nn.Conv2d(inputs, outputs, 3, stride=stride, padding=1), nn.ReLU(inplace=True),
                             nn.Conv2d(outputs, outputs, 3, padding=1), nn.ReLU(inplace=True))

    module_base: Any = nn.Module  # torch is not analysed by mypy (pyproject.toml), so its classes are Any

    class TinyUNet(module_base):
        def __init__(self) -> None:
            super().__init__()
            self.level1 = block(3, width)
            self.level2 = block(width, 2 * width, stride=2)
            self.level3 = block(2 * width, 2 * width, stride=2)
            self.up2 = block(4 * width, 2 * width)
            self.up1 = block(3 * width, width)
            self.head = nn.Conv2d(width, classes, 1)

        def forward(self, rgb):
            one = self.level1(rgb)
            two = self.level2(one)
            three = self.level3(two)
            # Upsampled to the skip's own size, so any frame size works (odd sizes included).
            up = functional.interpolate(three, size=two.shape[-2:], mode="nearest")
            two = self.up2(torch.cat([up, two], dim=1))
            up = functional.interpolate(two, size=one.shape[-2:], mode="nearest")
            return self.head(self.up1(torch.cat([up, one], dim=1)))

    return TinyUNet()


def split_by_trial(frames: list[dict], fraction: float, seed: int) -> tuple[list[dict], list[dict], list[str]]:
    trials = sorted({f["trial_id"] for f in frames})
    order = np.random.default_rng(seed).permutation(len(trials))
    held = max(1, round(fraction * len(trials))) if len(trials) > 1 and fraction > 0 else 0
    validation = sorted(trials[i] for i in order[:held])
    return ([f for f in frames if f["trial_id"] not in validation],
            [f for f in frames if f["trial_id"] in validation], validation)


def _crop_batch(images: list[np.ndarray], labels: list[np.ndarray], options: TrainOptions, rng: np.random.Generator,
                objects: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    size = options.crop
    xs, ys = [], []
    for _ in range(options.batch):
        index = int(rng.integers(len(images)))
        image, label, pixels = images[index], labels[index], objects[index]
        height, width = label.shape
        if len(pixels) and rng.random() < options.object_crop_fraction:
            row, col = pixels[int(rng.integers(len(pixels)))]
            top = int(np.clip(row - size // 2 + rng.integers(-size // 4, size // 4 + 1), 0, height - size))
            left = int(np.clip(col - size // 2 + rng.integers(-size // 4, size // 4 + 1), 0, width - size))
        else:
            top, left = int(rng.integers(height - size + 1)), int(rng.integers(width - size + 1))
        x = image[top:top + size, left:left + size]
        y = label[top:top + size, left:left + size]
        if rng.random() < 0.5:
            x, y = x[:, ::-1], y[:, ::-1]
        if rng.random() < 0.5:
            x, y = x[::-1], y[::-1]
        gain = np.float32(rng.uniform(0.85, 1.15))  # lighting varies with the endoscope's distance
        xs.append(np.clip(x.astype(np.float32) * gain, 0, 255).transpose(2, 0, 1) / np.float32(255.0))
        ys.append(y.astype(np.int64))
    return np.ascontiguousarray(np.stack(xs)), np.ascontiguousarray(np.stack(ys))


def class_weights(labels: list[np.ndarray]) -> np.ndarray:
    """Inverse square root of each class's pixel frequency, background 1, capped at 20."""
    counts = np.bincount(np.concatenate([lab.ravel() for lab in labels]), minlength=len(CLASS_IDS)).astype(float)
    frequency = counts / counts.sum()
    weights = np.where(counts > 0, np.sqrt(frequency[0] / np.maximum(frequency, 1e-12)), 1.0)
    return np.minimum(weights, 20.0).astype(np.float32)


def intersection_over_union(predicted: list[np.ndarray], truth: list[np.ndarray]) -> dict[str, float | None]:
    """IoU per class over all the frames' pixels; None for a class in neither prediction nor truth."""
    result: dict[str, float | None] = {}
    for name, class_id in CLASS_IDS.items():
        intersection = sum(int(np.count_nonzero((p == class_id) & (t == class_id))) for p, t in zip(predicted, truth))
        union = sum(int(np.count_nonzero((p == class_id) | (t == class_id))) for p, t in zip(predicted, truth))
        result[name] = round(intersection / union, 4) if union else None
    return result


def train(data: Path, out: Path, options: TrainOptions = TrainOptions(),
          progress: Callable[[int, int, float], None] | None = None) -> TrainResult:
    """Train on the data set at ``data`` and write the ONNX model to ``out``."""
    manifest = read_manifest(data)  # a bad --data is reported before torch loads (seconds)
    torch = _require_torch()
    train_frames, validation_frames, validation_trials = split_by_trial(
        manifest["frames"], options.validation_fraction, options.seed)
    if not train_frames:
        raise UsageError(f"data set {data}: no frames left to train on after the validation split")
    loaded = [load_frame_arrays(data, f) for f in train_frames]
    images, labels = [rgb for rgb, _ in loaded], [classes for _, classes in loaded]
    if min(lab.shape[0] for lab in labels) < options.crop or min(lab.shape[1] for lab in labels) < options.crop:
        raise UsageError(f"--crop {options.crop} is larger than a frame of the data set")
    objects = [np.argwhere(lab > 0) for lab in labels]

    torch.manual_seed(options.seed)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    rng = np.random.default_rng(options.seed)
    network = build_network(options.width)
    optimiser = torch.optim.Adam(network.parameters(), lr=options.learning_rate)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=max(1, options.steps))
    loss_function = torch.nn.CrossEntropyLoss(weight=torch.from_numpy(class_weights(labels)))
    result = TrainResult(options, len(train_frames), len(validation_frames), validation_trials,
                         parameters=sum(p.numel() for p in network.parameters()))
    chunk = max(1, options.steps // 10)
    running: list[float] = []
    network.train()
    for step in range(options.steps):
        x, y = _crop_batch(images, labels, options, rng, objects)
        loss = loss_function(network(torch.from_numpy(x)), torch.from_numpy(y))
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        schedule.step()
        value = loss.item()
        running.append(value)
        if len(running) == chunk or step == options.steps - 1:
            result.losses.append(round(float(np.mean(running)), 5))
            running = []
        if progress is not None:
            progress(step + 1, options.steps, value)

    network.eval()
    evaluated = validation_frames or train_frames  # a one-trial data set: IoU on what it trained on
    predicted, truth = [], []
    with torch.no_grad():
        for entry in evaluated:
            rgb, classes = load_frame_arrays(data, entry)
            x = torch.from_numpy(np.ascontiguousarray(rgb.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0)
            predicted.append(network(x)[0].argmax(0).numpy())
            truth.append(classes)
    result.iou = intersection_over_union(predicted, truth)
    export_onnx(network, out)
    from sufia.perception.onnx_model import file_sha256

    result.onnx_sha256 = file_sha256(Path(out))
    return result


def export_onnx(network, out: Path) -> None:
    """The contract's model: input 'rgb' (1, 3, H, W) float32 in [0, 1], output 'logits' (1, 5, H, W)."""
    torch = _require_torch()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        # The TorchScript exporter: deprecated in torch 2.9 but it needs no onnxscript and writes the same file each run.
        warnings.simplefilter("ignore")
        torch.onnx.export(network, (torch.zeros(1, 3, 64, 64),), str(out), input_names=["rgb"], output_names=["logits"],
                          dynamic_axes={"rgb": {2: "height", 3: "width"}, "logits": {2: "height", 3: "width"}},
                          opset_version=17, dynamo=False)
