"""Learned perception end to end: real recorded trials exported as a data set, a tiny network trained
on it and exported to ONNX, the ONNX plug-in on real frames, and the shipped `learned` module in a
recorded and replayed trial."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from sufia.perception.base import get_perception
from sufia.perception.onnx_model import CLASS_IDS, SHIPPED_MODEL, ModelContractError, OnnxPerception, file_sha256
from sufia.records import FrameRecord
from sufia.replay.runner import replay_trial
from sufia.runner import TrialSpec, run_trial
from sufia.store.store import Store


def sufia(*args: str, store: Path, timeout: float = 300) -> subprocess.CompletedProcess:
    env = {**os.environ, "SUFIA_STORE": str(store), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.run([sys.executable, "-m", "sufia.cli", *args], capture_output=True, text=True, env=env, timeout=timeout)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A store with two real needle-lift trials (different variants) and the data set exported from it."""
    root = tmp_path_factory.mktemp("learned")
    with Store.open(root / "store", create=True) as store:
        ids = [run_trial(TrialSpec(task="needle_lift", seed=seed, variant=variant), store).id
               for seed, variant in ((3, "N1"), (4, "N4"))]
    exported = sufia("perception", "dataset", "--where", "task=needle_lift", "--out", str(root / "data"), "--format", "json",
                     store=root / "store")
    assert exported.returncode == 0, exported.stderr
    return root, ids, json.loads(exported.stdout)


def test_dataset_holds_every_recorded_frame_with_its_instance_masks(recorded):
    root, ids, summary = recorded
    manifest = json.loads((root / "data" / "manifest.json").read_text())
    assert summary["trials"] == 2 and summary["frames"] == len(manifest["frames"]) > 2
    assert manifest["classes"] == CLASS_IDS and {f["trial_id"] for f in manifest["frames"]} == set(ids)
    entry = manifest["frames"][0]
    with Store.open(root / "store") as store:
        frames = [r for r in store.read_trial(entry["trial_id"]).records if isinstance(r, FrameRecord)]
    frame = next(r.frame for r in frames if r.meta.frame_index == entry["frame_index"])
    rgb = cv2.cvtColor(cv2.imread(str(root / "data" / entry["rgb"])), cv2.COLOR_BGR2RGB)
    assert np.array_equal(rgb, frame.rgb)
    instances = cv2.imread(str(root / "data" / entry["instances"]), cv2.IMREAD_UNCHANGED)
    classes = cv2.imread(str(root / "data" / entry["classes"]), cv2.IMREAD_UNCHANGED)
    (needle_number,) = [int(n) for n, o in entry["objects"].items() if o["class"] == "needle"]
    (needle_id,) = [i for i, label in frame.labels.items() if label == "needle"]
    assert instances.dtype == np.uint16
    assert np.array_equal(instances == needle_number, frame.segmentation == needle_id)
    assert np.array_equal(classes == CLASS_IDS["needle"], frame.segmentation == needle_id)
    depth = cv2.imread(str(root / "data" / entry["depth"]), cv2.IMREAD_UNCHANGED) * manifest["depth_scale_m"]
    assert np.allclose(depth[frame.segmentation == needle_id], frame.depth[frame.segmentation == needle_id], atol=1e-4)


def test_dataset_refuses_an_existing_data_set_and_a_filter_matching_nothing(recorded):
    root, _, _ = recorded
    again = sufia("perception", "dataset", "--out", str(root / "data"), store=root / "store")
    assert again.returncode == 2 and "already holds a data set" in again.stderr
    none = sufia("perception", "dataset", "--where", "task=shunt_insertion", "--out", str(root / "empty"), store=root / "store")
    assert none.returncode == 2 and "no complete trials match" in none.stderr


def test_screen_runs_a_model_on_every_recorded_frame_per_variant_and_object(recorded):
    root, ids, _ = recorded
    done = sufia("perception", "screen", "--perception", "learned", "--where", "task=needle_lift", "--format", "json",
                 store=root / "store")
    assert done.returncode == 0, done.stderr
    rows = json.loads(done.stdout)["rows"]
    with Store.open(root / "store") as store:
        queries = sum(1 for i in ids for r in store.read_trial(i).records
                      if isinstance(r, FrameRecord) and r.meta.reason == "perception")
    assert [(r["variant"], r["object"]) for r in rows] == [("N1", "needle"), ("N4", "needle")]
    assert sum(r["frames"] for r in rows) == queries
    for row in rows:
        assert row["recorded_modules"] == ["sim-segmentation"] and row["recorded_median_error_m"] is not None
        # Ground truth is the body origin (/tf), which for the irregular N4 is ~2.5 mm off the box centre any
        # module reports; the learned module is off by ~6 mm more where the instrument hides part of the needle.
        assert row["found_rate"] == 1.0 and row["median_error_m"] < 0.01, row


def test_training_lowers_the_loss_and_exports_a_model_that_runs(recorded, tmp_path):
    pytest.importorskip("torch")
    root, _, _ = recorded
    done = sufia("perception", "train", "--data", str(root / "data"), "--out", str(tmp_path / "tiny.onnx"),
                 "--steps", "40", "--batch", "4", "--crop", "48", "--width", "4", "--seed", "1", store=root / "store")
    assert done.returncode == 0, done.stderr
    result = json.loads(done.stdout)  # stdout holds only the JSON document (the progress bar is on stderr)
    assert result["validation_trials"] and result["validation_frames"] > 0  # one of the two trials held out
    assert result["losses"][-1] < result["losses"][0]
    assert set(result["iou"]) == set(CLASS_IDS) and result["iou"]["background"] > 0.5
    module = get_perception(f"onnx:{tmp_path / 'tiny.onnx'}")
    assert module.model.sha256 == result["onnx_sha256"] == file_sha256(tmp_path / "tiny.onnx")
    manifest = json.loads((root / "data" / "manifest.json").read_text())
    with Store.open(root / "store") as store:
        frame = next(r.frame for r in store.read_trial(manifest["frames"][0]["trial_id"]).records if isinstance(r, FrameRecord))
    labels = module.model.labels(frame.rgb)
    assert labels.shape == frame.rgb.shape[:2] and set(np.unique(labels)) <= set(CLASS_IDS.values())
    assert isinstance(module.detect(frame, "needle"), list)
    missing = sufia("perception", "train", "--data", str(tmp_path), "--out", str(tmp_path / "x.onnx"), store=root / "store")
    assert missing.returncode == 2 and "not a data set" in missing.stderr


def test_a_model_breaking_the_contract_is_refused_with_its_name(tmp_path):
    onnx = pytest.importorskip("onnx")
    from onnx import TensorProto, helper

    graph = helper.make_graph([helper.make_node("Identity", ["x"], ["y"])], "flat",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [1, 3])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [1, 3])])
    path = tmp_path / "flat.onnx"
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)]), path)
    with pytest.raises(ModelContractError, match="flat.onnx.*one float32 input"):
        OnnxPerception(path)
    bad = sufia("trial", "run", "--perception", f"onnx:{tmp_path / 'absent.onnx'}", store=tmp_path / "s")
    assert bad.returncode == 2 and "absent.onnx" in bad.stderr and "not found" in bad.stderr


def test_shipped_model_lifts_the_needle_replays_identically_and_names_its_weights(tmp_path):
    assert SHIPPED_MODEL.stat().st_size < 1_000_000
    with Store.open(tmp_path / "store", create=True) as store:
        summary = run_trial(TrialSpec(task="needle_lift", seed=5, variant="N2", perception="learned"), store)
        assert summary.outcome == "success", summary.reason
        header = store.read_trial(summary.id).header
        assert header.perception == "learned"
        assert header.versions["perception_model_sha256"] == file_sha256(SHIPPED_MODEL)
        report = replay_trial(store, summary.id)
        assert report.identical and not report.warnings, report.as_dict()
        assert store.read_trial(report.replay_id).header.versions["perception_model_sha256"] == file_sha256(SHIPPED_MODEL)


def test_the_cli_starts_without_torch_or_onnxruntime():
    script = "import sys, sufia.cli.main; print(sorted({'torch', 'onnxruntime', 'onnx'} & set(sys.modules)))"
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "[]", done.stderr


def test_a_replay_names_weights_that_changed_since_the_recording(tmp_path):
    onnx = pytest.importorskip("onnx")
    weights = tmp_path / "needle.onnx"
    weights.write_bytes(SHIPPED_MODEL.read_bytes())
    with Store.open(tmp_path / "store", create=True) as store:
        summary = run_trial(TrialSpec(task="needle_lift", seed=2, variant="N3", perception=f"onnx:{weights}"), store)
        header = store.read_trial(summary.id).header
        assert header.perception == f"onnx:{weights}"
        assert header.versions["perception_model"] == str(weights)
        assert header.versions["perception_model_sha256"] == file_sha256(SHIPPED_MODEL)
        # The same network in a file with other bytes (a new doc string): other weights as far as provenance goes.
        model = onnx.load(str(weights))
        model.doc_string = "retrained"
        changed = tmp_path / "changed" / "needle.onnx"
        changed.parent.mkdir()
        onnx.save(model, str(changed))
        weights.write_bytes(changed.read_bytes())
        report = replay_trial(store, summary.id)
        assert any("perception weights differ" in w and file_sha256(SHIPPED_MODEL)[:12] in w for w in report.warnings), report.warnings
        assert report.identical  # the same network: the same masks, so the same trial
