"""Perception modules: RGB-D frames to object poses.

Pipeline (sufia.perception.pipeline): an object's pixel mask -> drop silhouette pixels whose
depth jumps behind their neighbours -> back-projection with the intrinsics and
``world_from_camera`` (OpenCV convention) -> world points of the visible surface -> oriented
box (centre, axes longest first, extents). Needles additionally get a RANSAC circle in their
plane (scikit-image) and grasp candidates on the wire, middle of the visible arc first.

Grasp yaw: the gripper points down and the jaws close along ``(cos yaw, sin yaw, 0)``,
yaw in [-pi/2, pi/2); for a needle that direction is perpendicular to the wire's tangent.
Grasp positions are on the visible (upper) surface of the wire.

Modules, chosen with ``--perception``:
- ``sim-segmentation``: masks from the renderer's instance segmentation (ground truth);
- ``color``: masks from the RGB image alone (HSV thresholds, morphology, components).
"""
