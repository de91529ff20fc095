"""Simulated dVRK workspace in MuJoCo: arms, scene, camera, controller, grasping.

Modules, one concern each:

- ``palette``        scene colours (what perception's colour segmentation relies on)
- ``psm``            the PSM arm (assets/psm.xml): RCM kinematics, dVRK limits, joint names, actuators
- ``scene``          the whole scene (assets/scene.xml + arms + objects) as one MjSpec (``build_scene``)
- ``ik``             inverse kinematics of one arm (``ArmIK``), refusing unreachable targets
- ``controller``     Cartesian moves at bounded speed, jaw open/close, hold (``Controller``)
- ``grasp``          SurRoL-style activated weld grasp (``GraspManager``)
- ``perturbations``  scenario perturbations (move / hide an object, grasp slip)
- ``camera``         the endoscope's RGB, depth and segmentation (``Endoscope``)
- ``scenario``       what varies between trials of a task (``Scenario``); tasks sample it
- ``workspace``      one trial's simulation, the only place physics advances (``Workspace``)
- ``images``         PNG files of a camera frame (``sufia sim render``)
- ``spec_values``    numbers set on an MjSpec, rounded as the scene always rounded them
- ``phantoms``, ``vessel``, ``tubes``  the phantom objects, added to the scene's MjSpec

Nothing here imports a task: tasks build on the simulator, not the other way round.
"""
