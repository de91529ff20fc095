"""Simulated dVRK workspace in MuJoCo: arms, scene, camera, controller, grasping."""
