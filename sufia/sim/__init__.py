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
- ``workspace``      one trial's simulation, the only place physics advances (``Workspace``)
- ``images``, ``run`` what ``sufia sim solve`` / ``sufia sim render`` do
"""
