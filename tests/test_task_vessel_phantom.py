"""The vessel phantom on its own: a real MuJoCo model pulled by a welded mocap probe."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from sufia.sim.vessel import VesselGeometry, VesselState, add_vessel, segment_body

PROBE_SCENE = """<mujoco><option timestep="0.001" integrator="implicitfast"/><worldbody>
<geom name="pad" type="box" size="0.05 0.05 0.005" pos="0 0 0.005"/>
<body name="probe" mocap="true" pos="0 0 0.1"><geom type="sphere" size="0.001" contype="0" conaffinity="0"/></body>
</worldbody><equality><weld name="pull" body1="probe" body2="{target}" active="false" solref="0.002 1"/></equality></mujoco>"""


class ProbedVessel:
    """A vessel with a mocap probe that can grab one stave rigidly and move it."""

    def __init__(self, target: int | None = None):
        self.geo = VesselGeometry(centre=(0.01, -0.02), base_z=0.01)
        target = self.geo.leftmost_segment if target is None else target
        self.target = target
        spec = mujoco.MjSpec.from_string(PROBE_SCENE.format(target=segment_body(target)))
        add_vessel(spec, self.geo)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.state = VesselState(self.model, self.data, self.geo)
        self.body = self.model.body(segment_body(target)).id

    def grab(self) -> None:
        self.data.mocap_pos[0] = self.data.xpos[self.body]
        self.data.mocap_quat[0] = self.data.xquat[self.body]
        self.model.eq_data[0][:] = 0.0
        self.model.eq_data[0][6] = 1.0  # identity relative pose: weld where it is now
        self.data.eq_active[0] = 1

    def release(self) -> None:
        self.data.eq_active[0] = 0

    def move_probe(self, offset: np.ndarray, steps: int = 400) -> None:
        start = self.data.mocap_pos[0].copy()
        for k in range(steps):
            self.data.mocap_pos[0] = start + np.asarray(offset) * min(1.0, (k + 1) / (0.75 * steps))
            mujoco.mj_step(self.model, self.data)

    def pull_force(self) -> float:
        """Magnitude of the constraint force the weld applies to the stave's joints."""
        dofs = [self.model.jnt_dofadr[j] for j in range(self.model.njnt) if self.model.jnt_bodyid[j] == self.body]
        return float(np.linalg.norm(self.data.qfrc_constraint[dofs]))


def test_rest_state_is_the_undeformed_ring():
    v = ProbedVessel()
    for _ in range(500):
        mujoco.mj_step(v.model, v.data)
    assert np.abs(v.state.radial_displacements()).max() < 1e-5
    assert v.state.opening_area() == pytest.approx(v.state.rest_opening_area(), rel=1e-3)
    assert v.state.left_point()[2] == pytest.approx(v.geo.top_z, abs=2e-4)
    assert v.state.left_point()[0] == pytest.approx(v.geo.centre[0] - v.geo.radius, abs=1e-5)


def test_pulling_the_rim_dilates_against_a_growing_restoring_force():
    v = ProbedVessel()
    v.grab()
    v.move_probe([-0.0025, 0.0, 0.0])
    force_half = v.pull_force()
    v.move_probe([-0.0025, 0.0, 0.0])
    force_full = v.pull_force()
    disp = v.state.radial_displacements()
    assert disp[v.geo.leftmost_segment] > 0.0045  # the grasped stave followed the 5 mm pull
    assert force_full > 1.6 * force_half > 0.01  # spring-like: about twice the force at twice the stretch
    neighbours = [v.geo.leftmost_segment - 1, v.geo.leftmost_segment + 1]
    assert (disp[neighbours] > 0.0003).all()  # hoop tension drags the neighbours outward
    assert np.abs(disp[list(v.geo.clamp_segments)]).max() < 1e-9  # the clamps hold
    assert v.state.opening_width_x() - v.state.rest_opening_width_x() > 0.0045
    assert v.state.opening_area() > 1.05 * v.state.rest_opening_area()


def test_released_rim_springs_back():
    v = ProbedVessel()
    v.grab()
    v.move_probe([-0.005, 0.0, 0.0])
    v.release()
    for _ in range(600):
        mujoco.mj_step(v.model, v.data)
    assert np.abs(v.state.radial_displacements()).max() < 3e-4


def test_a_clamped_point_does_not_move():
    v = ProbedVessel(target=VesselGeometry(centre=(0, 0), base_z=0).clamp_segments[0])
    before = v.state.segment_positions().copy()
    for _ in range(300):
        mujoco.mj_step(v.model, v.data)
    assert np.allclose(v.state.segment_positions()[list(v.geo.clamp_segments)], before[list(v.geo.clamp_segments)])
