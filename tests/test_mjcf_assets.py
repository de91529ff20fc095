"""The scene is built from MJCF asset files through mujoco.MjSpec (sufia/sim/assets/scene.xml and
psm.xml, the objects through the spec API) and compiles to exactly the model 0.1.0 built from its
generated text: the scene.xml attached to every legacy file compiles to the same bytes (MuJoCo's
binary model) as this software builds for the recorded scenario. A trial file now also carries
that binary model, since MuJoCo's XML writer keeps only 6 significant digits."""

from __future__ import annotations

from xml.etree import ElementTree

import mujoco
import pytest
from test_legacy_files import LEGACY, LEGACY_IDS, RECORDING_PLATFORM_HERE
from trial_helpers import open_store

from sufia.sim.psm import ARM_JOINTS, JAW_JOINTS, PSM_XML
from sufia.sim.scenario import Scenario
from sufia.sim.scene import SCENE_XML, model_bytes
from sufia.store.reader import read_trial_file
from sufia.tasks.base import get_task


@pytest.mark.parametrize("trial_id", LEGACY_IDS)
def test_legacy_scenes_compile_to_the_model_this_software_builds(trial_id):
    trial = read_trial_file(LEGACY / "trials" / f"{trial_id}.mcap")
    recorded = mujoco.MjModel.from_xml_string(trial.attachments["scene.xml"].decode())
    task = get_task(trial.header.task)
    with task.build(Scenario.from_dict(trial.header.scenario)) as workspace:
        assert workspace.model_bytes == model_bytes(recorded)
        assert workspace.scene_sha256 != trial.header.scene_sha256  # the text did change: written by MjSpec now


def test_the_assets_use_visual_and_collision_classes_and_keep_the_element_names():
    psm = mujoco.MjSpec.from_file(str(PSM_XML))
    classes = {geom.classname.name for geom in psm.geoms}
    assert classes == {"instrument", "instrument_joint", "jaw"}
    tree = ElementTree.parse(PSM_XML).getroot()
    for nested in ("visual']/default[@class='instrument", "visual']/default[@class='instrument_joint", "collision']/default[@class='jaw"):
        assert tree.find(f"default/default[@class='{nested}']") is not None, nested
    assert tree.find("default/default[@class='visual']/geom").get("contype") == "0"  # visual geoms never collide
    assert {j.name for j in psm.joints} == set(ARM_JOINTS) | set(JAW_JOINTS)
    assert {b.name for b in psm.bodies} >= {"base", "wrist_yaw_link", "jaw1", "jaw2"} and psm.site("tip") is not None
    scene = mujoco.MjSpec.from_file(str(SCENE_XML))
    assert scene.camera("endoscope") is not None and scene.body("table") is not None and scene.body("tissue_pad") is not None


def test_a_trial_file_carries_the_exact_model_and_a_scene_text_that_compiles(tmp_path):
    from sufia.runner import TrialSpec, run_trial

    store = open_store(tmp_path)
    result = run_trial(TrialSpec(task="needle_lift", seed=1), store)
    trial = store.read_trial(result.id)
    task = get_task("needle_lift")
    with task.build(Scenario.from_dict(trial.header.scenario)) as workspace:
        assert trial.attachments["scene.mjb"] == workspace.model_bytes
        assert trial.attachments["scene.xml"].decode() == workspace.mjcf
    text_model = mujoco.MjModel.from_xml_string(trial.attachments["scene.xml"].decode())
    assert [text_model.body(i).name for i in range(text_model.nbody)] == [workspace.model.body(i).name for i in range(workspace.model.nbody)]
    # MuJoCo writes 6 significant digits, so the text alone is not the exact model: that is why scene.mjb travels too.
    assert model_bytes(text_model) != workspace.model_bytes


def test_a_legacy_file_replays_strictly_with_no_scene_warning(tmp_path):
    """--strict refuses any provenance warning: a 0.1.0 two-arm trial has none about its scene, only the
    grasp rule's change; forced, it replays identically."""
    import json
    import shutil

    from test_legacy_files import sufia

    store = tmp_path / "store"
    (store / "trials").mkdir(parents=True)
    shutil.copy(LEGACY / "sufia-store.json", store)
    handover = next(i for i in LEGACY_IDS if read_trial_file(LEGACY / "trials" / f"{i}.mcap").header.task == "needle_handover")
    shutil.copy(LEGACY / "trials" / f"{handover}.mcap", store / "trials")
    assert sufia("store", "reindex", store=store).returncode == 0
    # The grasp rule changed since 0.1.0 (antipodal-weld/2), and strict says so; the scene did not.
    refused = sufia("replay", handover, "--strict", "--format", "json", store=store)
    assert refused.returncode == 1 and "grasp rule two-jaw-contact-weld/0" in " ".join(refused.stderr.split())
    assert "scene differs" not in refused.stderr
    replayed = sufia("replay", handover, "--strict", "--force", "--format", "json", store=store)
    (report,) = json.loads(replayed.stdout)["replays"]
    if RECORDING_PLATFORM_HERE:  # elsewhere its floating point differs: see test_legacy_files
        assert replayed.returncode == 0, replayed.stdout + replayed.stderr
        assert report["identical"] is True
    else:
        assert replayed.returncode == 1 and report["divergence"] is not None, replayed.stdout + replayed.stderr
    assert report["warnings"] == [
        "software change: recorded with grasp rule two-jaw-contact-weld/0, replaying with grasp rule antipodal-weld/2"
    ]
