"""The shunt and the large tube on their own: a real MuJoCo model, the shunt carried by a welded mocap probe."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from sufia.sim.tubes import LIFT_HEIGHT, ShuntGeometry, ShuntState, add_large_tube, add_shunt, tube_for_shunt

PROBE_SCENE = """<mujoco><option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="10"/><worldbody>
<geom name="pad" type="box" size="0.08 0.06 0.005" pos="0 0 0.005"/>
<body name="probe" mocap="true" pos="0 0 0.1"><geom type="sphere" size="0.001" contype="0" conaffinity="0"/></body>
</worldbody><equality><weld name="hold" body1="probe" body2="shunt" active="false" solref="0.002 1"/></equality></mujoco>"""


class ProbedShunt:
    def __init__(self, yaw: float = 0.25):
        self.shunt = ShuntGeometry(position=(-0.04, 0.005), yaw=yaw, base_z=0.01)
        self.tube = tube_for_shunt((0.02, 0.0), self.shunt)
        spec = mujoco.MjSpec.from_string(PROBE_SCENE)
        add_shunt(spec, self.shunt)
        add_large_tube(spec, self.tube)
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, self.data)
        self.state = ShuntState(self.model, self.data, self.tube)
        self.body = self.model.body("shunt").id

    def settle(self, steps: int = 500) -> None:
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)

    def grab(self) -> None:
        self.data.mocap_pos[0] = self.data.xpos[self.body]
        self.data.mocap_quat[0] = self.data.xquat[self.body]
        self.model.eq_data[0][:] = 0.0
        self.model.eq_data[0][6] = 1.0
        self.data.eq_active[0] = 1

    def carry_to(self, position, quat=None, steps: int = 500) -> None:
        start = self.data.mocap_pos[0].copy()
        for k in range(steps):
            self.data.mocap_pos[0] = start + (np.asarray(position) - start) * min(1.0, (k + 1) / (0.75 * steps))
            if quat is not None:
                self.data.mocap_quat[0] = quat
            mujoco.mj_step(self.model, self.data)


def insert(p: ProbedShunt, depth_of_centre: float) -> None:
    """Lift by the instruction's 8 mm, align with the bore, move horizontally until the centre is at that depth."""
    p.grab()
    c = p.state.centre()
    z = c[2] + LIFT_HEIGHT
    p.carry_to([c[0], c[1], z])
    p.carry_to([p.tube.opening_x - p.shunt.length / 2 - 0.004, p.tube.centre[1], z], quat=[1, 0, 0, 0])
    p.carry_to([p.tube.opening_x + depth_of_centre, p.tube.centre[1], z])


def test_shunt_lies_still_on_the_pad():
    p = ProbedShunt()
    start = p.state.centre()
    p.settle(1000)
    assert np.linalg.norm(p.state.centre() - start) < 5e-4
    assert p.state.centre()[2] == pytest.approx(p.shunt.rest_centre_z, abs=5e-4)
    assert p.state.length_inside() == 0.0


def test_lifting_by_the_instructed_height_reaches_the_bore_axis():
    p = ProbedShunt()
    p.settle(200)
    lifted_z = p.state.centre()[2] + LIFT_HEIGHT
    assert lifted_z == pytest.approx(p.tube.axis_z, abs=5e-4)
    assert p.tube.bore_radius > 3 * p.shunt.radius


def test_inserted_and_released_shunt_stays_in_the_bore():
    p = ProbedShunt()
    p.settle(200)
    insert(p, depth_of_centre=-0.002)  # the jaws at the middle stop just short of the opening
    assert p.state.length_inside() > 0.009
    p.data.eq_active[0] = 0
    p.settle(1000)
    assert p.state.length_inside() > 0.008
    lead = p.state.leading_end()
    assert p.state.depth_past_opening(lead) > 0.008
    assert p.state.distance_from_axis(lead) < p.tube.bore_radius


def test_shunt_released_beside_the_tube_falls_outside():
    p = ProbedShunt()
    p.settle(200)
    p.grab()
    c = p.state.centre()
    p.carry_to([p.tube.opening_x + 0.01, p.tube.centre[1] + p.tube.outer_radius + 0.006, c[2] + LIFT_HEIGHT], quat=[1, 0, 0, 0])
    p.data.eq_active[0] = 0
    p.settle(1000)
    assert p.state.length_inside() == 0.0
    assert p.state.centre()[2] < p.shunt.rest_centre_z + 1e-3  # back on the pad


def test_the_bore_is_open_only_at_the_ends():
    p = ProbedShunt()
    tube_geoms = [g for g in range(p.model.ngeom) if p.model.geom_bodyid[g] == p.model.body("large_tube").id]
    assert len(tube_geoms) >= 16
    # A horizontal ray along the axis passes through the whole bore untouched ...
    geomid = np.zeros(1, dtype=np.int32)
    origin = np.array([p.tube.opening_x - 0.01, p.tube.centre[1], p.tube.axis_z])
    dist = mujoco.mj_ray(p.model, p.data, origin, np.array([1.0, 0, 0]), None, 1, -1, geomid)
    assert dist == -1 or dist > p.tube.length + 0.01
    # ... while rays from the axis outward hit the wall in every direction.
    centre = np.array([p.tube.centre[0], p.tube.centre[1], p.tube.axis_z])
    for a in np.linspace(0, 2 * math.pi, 24, endpoint=False):
        direction = np.array([0.0, math.cos(a), math.sin(a)])
        dist = mujoco.mj_ray(p.model, p.data, centre, direction, None, 1, -1, geomid)
        assert p.tube.bore_radius * 0.95 < dist < p.tube.outer_radius
