"""Simulated dVRK workspace in MuJoCo: arms, scene, camera, controller, grasping.

Modules, one concern each:

- ``palette``        scene colours (what perception's colour segmentation relies on)
- ``psm``            the PSM arm as MJCF: RCM kinematics, dVRK limits, joint names, actuators
- ``scene``          the whole scene as one MJCF string (``build_scene``, ``SceneObject``, ``Scene``)
- ``ik``             inverse kinematics of one arm (``ArmIK``), refusing unreachable targets
- ``controller``     Cartesian moves at bounded speed, jaw open/close, hold (``Controller``)
- ``grasp``          SurRoL-style activated weld grasp (``GraspManager``)
- ``perturbations``  scenario perturbations (move / hide an object, grasp slip)
- ``camera``         the endoscope's RGB, depth and segmentation (``Endoscope``)
- ``scenario``       what varies between trials of a task (``Scenario``); tasks sample it
- ``workspace``      one trial's simulation, the only place physics advances (``Workspace``)
- ``images``         PNG files of a camera frame (``sufia sim render``)
- ``mjcf_pieces``, ``phantoms``, ``vessel``, ``tubes``  the phantom objects as MJCF pieces

Nothing here imports a task: tasks build on the simulator, not the other way round.
"""
