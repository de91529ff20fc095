"""Scene composition: one- and two-arm set-ups, task objects plugged in, bad objects refused."""

import mujoco
import pytest

from sufia.sim.psm import ARM_JOINTS, ARM_LIMITS, JAW_JOINTS
from sufia.sim.scenario import Scenario
from sufia.sim.scene import OBJECT_CONAFFINITY, OBJECT_CONTYPE, PAD_TOP, SceneObject, build_scene
from sufia.sim.workspace import Workspace


def add_box(spec: mujoco.MjSpec) -> None:
    body = spec.worldbody.add_body(name="block", pos=[0.01, 0.0, PAD_TOP + 0.002])
    body.add_freejoint()
    body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[0.003, 0.003, 0.002], mass=0.002, rgba=[0.15, 0.3, 0.9, 1.0],
                  contype=OBJECT_CONTYPE, conaffinity=OBJECT_CONAFFINITY)


@pytest.mark.parametrize("arms", [("PSM1",), ("PSM1", "PSM2")])
def test_arm_set_ups_compile_with_the_dvrk_joints_and_limits(arms):
    scene = build_scene(arms)
    model = scene.compile()
    for arm in arms:
        for name, (lo, hi) in zip(ARM_JOINTS, ARM_LIMITS):
            jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{arm}_{name}")
            assert jid >= 0 and tuple(model.jnt_range[jid]) == pytest.approx((lo, hi))
        for name in JAW_JOINTS:
            assert mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{arm}_{name}") >= 0
    assert model.nu == 8 * len(arms)
    assert all(model.body_gravcomp[b] == 1 for b in range(model.nbody) if model.body(b).name.startswith("PSM"))
    assert model.cam("endoscope").id >= 0 and model.vis.global_.offwidth == 512
    assert scene.sha256 == build_scene(arms).sha256
    # The attached text is MJCF that compiles on its own, names and all.
    from_text = mujoco.MjModel.from_xml_string(scene.mjcf)
    assert [from_text.body(i).name for i in range(from_text.nbody)] == [model.body(i).name for i in range(model.nbody)]


def test_a_task_object_plugs_in_graspable_and_segmented():
    scene = build_scene(("PSM1",), [SceneObject("block", "shunt", body="block", graspable=True)], builders=[add_box])
    ws = Workspace(scene, Scenario("custom", 0, None, {}), {"PSM1": (0.01, 0.0, 0.03, 0.0)})
    with ws:
        ws.step(100)
        assert ws.object_names() == ["block"]
        assert ws.object_pose("block").position[2] == pytest.approx(PAD_TOP + 0.002, abs=2e-4)
        frame = ws.render()
        block_id = next(i for i, label in frame.labels.items() if label == "shunt")
        assert (frame.segmentation == block_id).sum() > 20
        c = ws.controller
        c.move_to("PSM1", (0.01, 0.0, PAD_TOP + 0.001), 0.0)
        c.close_jaw("PSM1")
        assert ws.grasped_object("PSM1") == "block"
        c.move_to("PSM1", (0.01, 0.0, 0.03))
        assert ws.object_pose("block").position[2] > 0.02


def test_bad_scene_objects_are_refused():
    with pytest.raises(ValueError, match="unique"):
        build_scene(("PSM1",), [SceneObject("table", "table", body="block")], builders=[add_box])
    with pytest.raises(ValueError, match="needs a body"):
        build_scene(("PSM1",), [SceneObject("blob", "vessel", graspable=True)])
    with pytest.raises(ValueError, match="PSM3"):
        build_scene(("PSM3",))
