"""The friction grasp (``--grasp friction``): no weld, the jaws hold by contact friction alone.

This is the physics the weld rule is calibrated against, and slower. The contacts between the
jaws and graspable objects are made stiff enough for a sub-millimetre wire to be held (DESIGN.md's
measured settings): elliptic friction cones, ``impratio`` 10, ``condim`` 6, solimp
(0.999, 0.9995, 0.0001), solref (0.002, 1). Jaws and graspable objects get the rule's documented
friction: sliding ``FRICTION_COEFFICIENT``, torsional ``FRICTION_COEFFICIENT * PATCH_RADIUS``, so
the two modes differ in mechanics only, not in assumed coefficients.

Both sides of every jaw-object contact get the same settings, so MuJoCo's mixing of the two geoms'
parameters cannot soften them (MuJoCo 4.2 has no per-geom ``solmix`` to set; 4.0 had one).

The settings are applied to the compiled model (the scene's MJCF text stays that of the weld
mode, so its hash names the scene; the trial header records the grasp mode).

An arm *holds* an object in this mode while its jaw is commanded closed and both jaws have been
in contact with the object for ``HOLD_DEBOUNCE_S``; it stops holding when that contact has been
gone for ``HOLD_DEBOUNCE_S`` (or the jaw opens). Holding and letting go are reported as ``grasp``
and ``release`` events, so a slip without an ``open_gripper`` is an execution failure here too.
Touching is not yet holding: the grasp probe (:mod:`sufia.tasks.grasp_probe`), which the weld rule
is calibrated with, counts a grasp only when the jaws reached around the object (the descent got
the tip to the grasp point instead of stopping on the object) and the object's material point at
the grasp followed the jaws through the lift.
"""

from __future__ import annotations

import mujoco
import numpy as np

from sufia.sim.grasp_rule import FRICTION_COEFFICIENT
from sufia.sim.grasp_slip import PATCH_RADIUS

IMPRATIO = 10.0
SOLIMP = (0.999, 0.9995, 0.0001, 0.5, 2.0)
SOLREF = (0.002, 1.0)
CONDIM = 6
ROLLING_FRICTION = 0.0001
HOLD_DEBOUNCE_S = 0.02


def stiffen_contacts(model: mujoco.MjModel, geoms: np.ndarray) -> None:
    """Make contacts involving ``geoms`` (the jaws and graspable objects) stiff, frictional ones."""
    model.opt.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    model.opt.impratio = IMPRATIO
    for g in geoms:
        model.geom_condim[g] = CONDIM
        model.geom_solimp[g] = SOLIMP
        model.geom_solref[g] = SOLREF
        model.geom_friction[g] = (FRICTION_COEFFICIENT, FRICTION_COEFFICIENT * PATCH_RADIUS, ROLLING_FRICTION)
