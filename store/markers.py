"""The 3D scene as visualization_msgs/MarkerArray (ROS 2 CDR; Foxglove's 3D panel and RViz 2 draw it).

Geometry comes from the MJCF attached to the trial (scene.xml): every geom of the world's static
bodies (table, tissue pad, ...) and of each scene object's subtree (needle arc segments, vessel ring
staves, shunt, tube), as the matching primitive (box -> CUBE, capsule/cylinder -> CYLINDER, sphere
and ellipsoid -> SPHERE, mesh -> CUBE of its bounding box). Each object's geoms keep their offset
from the object's body at the model's reference configuration and follow the body's pose from
ObjectPoses, so a MarkerArray is written at the state rate. The instruments are drawn as two jaws
at each tool tip (ArmState tip pose and jaw opening). Arm links and flexes are not drawn.

Which body an object is: the attachment ``scene_objects.json`` ({object: body}); without it an
object's name is taken as its body's name.

Speed: rosbags' serializer costs ~60 us a marker, which at the state rate would be most of the
recording cost. A CDR layout depends only on strings and array lengths, which stay the same for
a trial, so rosbags serializes the array once with a distinct sentinel stamp and pose per marker,
and each message only patches the stamps and poses found there (byte-equal to rosbags, tested),
the poses computed for all of an object's geoms at once.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass
from typing import Any

import numpy as np

from sufia.store.codecs import TYPESTORE

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
MARKERS_TOPIC = "/scene/markers"
CUBE, SPHERE, CYLINDER = 1, 2, 3
JAW_LENGTH = 0.0102  # tool tip beyond the wrist-yaw axis (sufia/sim/psm.py)
JAW_SIZE = (0.0016, 0.003)
JAW_RGBA = (0.75, 0.75, 0.8, 1.0)
_STAMP = struct.Struct("<iI")
_POSE = struct.Struct("<7d")
_F64 = struct.Struct("<d")
_SENTINEL_SEC = 0x5EC0_0001


MarkerKey = tuple[str, int, int, tuple]  # (ns, marker id, kind, rgba): what a marker is, apart from its pose


@dataclass(frozen=True)
class MarkerGeom:
    ns: str
    marker_id: int
    kind: int
    scale: tuple[float, float, float]
    rgba: tuple[float, float, float, float]
    body: str | None  # object whose pose it follows; None = static in world
    offset: np.ndarray  # 4x4 body_from_geom (world_from_geom when static)


def _quat_xyzw(m: np.ndarray) -> tuple[float, float, float, float]:
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(m, dtype=np.float64).reshape(-1))
    return float(q[1]), float(q[2]), float(q[3]), float(q[0])


def _geom_shape(model, g: int) -> tuple[int, tuple[float, float, float]] | None:
    import mujoco

    t, size = int(model.geom_type[g]), model.geom_size[g]
    types = mujoco.mjtGeom
    if t == types.mjGEOM_BOX:
        return CUBE, (2 * size[0], 2 * size[1], 2 * size[2])
    if t == types.mjGEOM_PLANE:
        return CUBE, (2 * size[0] or 1.0, 2 * size[1] or 1.0, 0.0005)
    if t in (types.mjGEOM_CAPSULE, types.mjGEOM_CYLINDER):
        length = 2 * size[1] + (2 * size[0] if t == types.mjGEOM_CAPSULE else 0.0)
        return CYLINDER, (2 * size[0], 2 * size[0], length)
    if t == types.mjGEOM_SPHERE:
        return SPHERE, (2 * size[0],) * 3
    if t == types.mjGEOM_ELLIPSOID:
        return SPHERE, (2 * size[0], 2 * size[1], 2 * size[2])
    if t == types.mjGEOM_MESH:
        half = model.geom_aabb[g][3:]
        return CUBE, (2 * half[0], 2 * half[1], 2 * half[2])
    return None


def scene_geoms(model, objects: dict[str, str]) -> list[MarkerGeom]:
    """The drawable geoms of a compiled scene; ``objects`` maps object names (the /tf frames) to body names."""
    import mujoco

    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    body_of_object = {}
    for name, body in objects.items():
        bid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body)
        if bid > 0:
            body_of_object[bid] = name
    geoms = []
    for g in range(model.ngeom):
        shape = _geom_shape(model, g)
        if shape is None or int(model.geom_group[g]) > 2:  # groups 3+ are collision helpers and sites
            continue
        owner, bid = None, int(model.geom_bodyid[g])
        chain = bid
        while chain != 0 and owner is None:  # the deepest object body above the geom
            owner = body_of_object.get(chain)
            chain = int(model.body_parentid[chain])
        if owner is None and (bid != 0 and int(model.body_weldid[bid]) != 0):
            continue  # moving but not an object: arm links (the jaws are drawn from ArmState)
        world_from_geom = np.eye(4)
        world_from_geom[:3, :3] = data.geom_xmat[g].reshape(3, 3)
        world_from_geom[:3, 3] = data.geom_xpos[g]
        if owner is not None:
            owner_bid = next(b for b, n in body_of_object.items() if n == owner)
            world_from_body = np.eye(4)
            world_from_body[:3, :3] = data.xmat[owner_bid].reshape(3, 3)
            world_from_body[:3, 3] = data.xpos[owner_bid]
            offset = np.linalg.inv(world_from_body) @ world_from_geom
        else:
            offset = world_from_geom
        matid = int(model.geom_matid[g])
        rgba = model.mat_rgba[matid] if matid >= 0 else model.geom_rgba[g]
        ns = owner or mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, bid) or "world"
        sx, sy, sz = (float(v) for v in shape[1])
        r, gr, b, a = (float(v) for v in rgba)
        geoms.append(MarkerGeom(ns, g, shape[0], (sx, sy, sz), (r, gr, b, a), owner, offset))
    return geoms


def _marker(ns: str, marker_id: int, kind: int, rgba: tuple, pose: tuple, scale: tuple, stamp: tuple[int, int],
            frame_id: str = "world"):
    M = TYPESTORE.types
    time = M["builtin_interfaces/msg/Time"]
    empty = np.zeros(0, np.uint8)
    return M["visualization_msgs/msg/Marker"](
        header=M["std_msgs/msg/Header"](stamp=time(sec=stamp[0], nanosec=stamp[1]), frame_id=frame_id),
        ns=ns, id=marker_id, type=kind, action=0,
        pose=M["geometry_msgs/msg/Pose"](position=M["geometry_msgs/msg/Point"](*pose[:3]),
                                         orientation=M["geometry_msgs/msg/Quaternion"](*pose[3:])),
        scale=M["geometry_msgs/msg/Vector3"](*scale), color=M["std_msgs/msg/ColorRGBA"](*rgba),
        lifetime=M["builtin_interfaces/msg/Duration"](sec=0, nanosec=0), frame_locked=False, points=[], colors=[],
        texture_resource="", texture=M["sensor_msgs/msg/CompressedImage"](
            header=M["std_msgs/msg/Header"](stamp=time(sec=0, nanosec=0), frame_id=""), format="", data=empty),
        uv_coordinates=[], text="", mesh_resource="", mesh_file=M["visualization_msgs/msg/MeshFile"](filename="", data=empty),
        mesh_use_embedded_materials=False)


def serialize_markers(markers: list) -> bytes:
    """rosbags' serializer (the reference the packer is tested against)."""
    return bytes(TYPESTORE.serialize_cdr(TYPESTORE.types[MARKER_ARRAY](markers=markers), MARKER_ARRAY))


@dataclass(frozen=True)
class _Layout:
    """A whole MarkerArray whose markers keep their order and sizes: later messages patch stamps and poses."""

    gaps: tuple[bytes, ...]  # the template's bytes between the patched fields, in order
    fills: tuple[int, ...]  # what goes after each gap: -1 the stamp, else the byte offset of a pose in the pose rows

    @classmethod
    def of(cls, entries: list[tuple[MarkerKey, tuple]]) -> _Layout:
        """Serialize the array once with a distinct sentinel stamp and pose per marker, and find them."""
        sentinels = [(tuple((8 * i + k + 1) * 1e-300 for k in range(7)), (_SENTINEL_SEC, i)) for i in range(len(entries))]
        template = serialize_markers([_marker(*key, pose, scale, stamp)
                                      for (key, scale), (pose, stamp) in zip(entries, sentinels)])
        patches = sorted([(template.index(_STAMP.pack(*stamp)), _STAMP.size, -1) for _pose, stamp in sentinels]
                         + [(template.index(_POSE.pack(*pose)), _POSE.size, _POSE.size * i)
                            for i, (pose, _stamp) in enumerate(sentinels)])
        gaps, start = [], 0
        for offset, size, _fill in patches:
            if offset < start:
                raise ValueError("marker template fields overlap")
            gaps.append(template[start:offset])
            start = offset + size
        gaps.append(template[start:])
        return cls(tuple(gaps), tuple(fill for _offset, _size, fill in patches))

    def message(self, stamp: tuple[int, int], poses: np.ndarray) -> bytes:
        packed_stamp = _STAMP.pack(*stamp)
        rows = np.ascontiguousarray(poses, dtype="<f8").tobytes()
        parts: list[bytes] = [b""] * (2 * len(self.fills) + 1)
        parts[0::2] = self.gaps
        parts[1::2] = [packed_stamp if at < 0 else rows[at:at + 56] for at in self.fills]
        return b"".join(parts)


def _pose_of(world_from: np.ndarray) -> tuple:
    p = world_from[:3, 3]
    return (float(p[0]), float(p[1]), float(p[2])) + _quat_xyzw(world_from[:3, :3])


def _quat_wxyz_of(m: np.ndarray) -> np.ndarray:
    x, y, z, w = _quat_xyzw(m)
    return np.array([w, x, y, z])


def _left_matrix(q: tuple[float, float, float, float]) -> np.ndarray:
    """L(q) with L(q) @ b = q * b (Hamilton product, wxyz)."""
    w, x, y, z = q
    return np.array([[w, -x, -y, -z], [x, w, -z, y], [y, z, w, -x], [z, -y, x, w]])


def _unit(q) -> tuple[float, float, float, float]:
    w, x, y, z = (float(v) for v in q)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def _rotation(q: tuple[float, float, float, float]) -> np.ndarray:
    return np.array(_rotation_rows(q))


def _rotation_rows(q: tuple[float, float, float, float]) -> tuple[tuple[float, float, float], ...]:
    """The rotation matrix of unit quaternion ``q`` (wxyz) as rows of floats."""
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


class SceneMarkers:
    """MarkerArray messages for one trial's scene; ``message`` is called with every ObjectPoses."""

    def __init__(self, geoms: list[MarkerGeom]) -> None:
        self.geoms = geoms
        self._static = [g for g in geoms if g.body is None]
        self._static_rows = np.array([_pose_of(g.offset) for g in self._static]).reshape(-1, 7)
        self._by_object: dict[str, tuple[list[MarkerGeom], np.ndarray, np.ndarray]] = {}
        for name in dict.fromkeys(g.body for g in geoms if g.body is not None):  # objects in order of appearance
            members = [g for g in geoms if g.body == name]
            self._by_object[name] = (members, np.array([g.offset[:3, 3] for g in members]),
                                     np.array([_quat_wxyz_of(g.offset[:3, :3]) for g in members]))
        self._tips: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        self._layouts: dict[tuple[tuple[str, ...], tuple[str, ...]], _Layout] = {}
        # The last rows computed per object and per arm, by their input's bytes: an object at rest (most of
        # them, most of the time) is not computed again, and the same inputs give the same rows.
        self._last_rows: dict[str, tuple[bytes, np.ndarray]] = {}

    @classmethod
    def from_scene(cls, model, attachments: dict[str, bytes]) -> SceneMarkers:
        """The markers of a compiled scene; the objects come from ``scene_objects.json`` when attached."""
        import mujoco

        if "scene_objects.json" in attachments:
            objects = json.loads(attachments["scene_objects.json"])
        else:  # free top-level bodies, named as themselves
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in range(model.nbody)]
            objects = {names[b]: names[b] for b in range(1, model.nbody)
                       if int(model.body_parentid[b]) == 0 and int(model.body_weldid[b]) != 0 and names[b]}
        return cls(scene_geoms(model, objects))

    def arm_state(self, arm: str, tip_position: np.ndarray, tip_quaternion: np.ndarray, jaw_angle: float) -> None:
        self._tips[arm] = (np.asarray(tip_position, dtype=np.float64), np.asarray(tip_quaternion, dtype=np.float64),
                           float(jaw_angle))

    def message(self, log_time_ns: int, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> bytes:
        """Static geoms, each object's geoms at the object's pose, and each arm's two jaws."""
        stamp = (log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)
        present = tuple(name for name in self._by_object if name in poses)
        arms = tuple(sorted(self._tips))
        layout = self._layouts.get((present, arms))
        if layout is None:  # which markers there are changes rarely: the layout is built once for each set
            entries = [((g.ns, g.marker_id, g.kind, g.rgba), g.scale) for g in self._static]
            for name in present:
                entries += [((g.ns, g.marker_id, g.kind, g.rgba), g.scale) for g in self._by_object[name][0]]
            for arm in arms:
                entries += [((f"{arm}_jaws", side, CUBE, JAW_RGBA), (JAW_SIZE[0], JAW_SIZE[1], JAW_LENGTH))
                            for side in (0, 1)]
            layout = self._layouts[(present, arms)] = _Layout.of(entries)
        rows = [self._static_rows]
        for name in present:
            position, quat = poses[name]
            key = np.asarray(position, dtype=np.float64).tobytes() + np.asarray(quat, dtype=np.float64).tobytes()
            rows.append(self._kept_rows(name, key, self._object_rows, name, position, quat))
        for arm in arms:
            tip, quat, jaw = self._tips[arm]
            key = tip.tobytes() + quat.tobytes() + _F64.pack(jaw)
            rows.append(self._kept_rows("\0" + arm, key, self._jaw_rows, tip, quat, jaw))
        return layout.message(stamp, np.concatenate(rows))

    def _kept_rows(self, name: str, key: bytes, compute: Any, *args: Any) -> np.ndarray:
        """The rows last computed for ``name`` if its input bytes ``key`` are unchanged, else ``compute(*args)``."""
        kept = self._last_rows.get(name)
        if kept is None or kept[0] != key:
            kept = self._last_rows[name] = (key, compute(*args))
        return kept[1]

    def _object_rows(self, name: str, position: np.ndarray, quat: np.ndarray) -> np.ndarray:
        """Pose rows (x y z, qx qy qz qw) of an object's geoms, the object at ``position``, ``quat`` (wxyz)."""
        _members, offset_p, offset_q = self._by_object[name]
        q = _unit(quat)
        world_p = offset_p @ _rotation(q).T + np.asarray(position)
        world_q = offset_q @ _left_matrix(q).T  # q * offset, row by row
        return np.concatenate([world_p, world_q[:, 1:], world_q[:, :1]], axis=1)

    @staticmethod
    def _jaw_rows(tip: np.ndarray, quat: np.ndarray, jaw: float) -> np.ndarray:
        """Tip site: z out of the jaws, x the closing direction; each jaw pivots JAW_LENGTH behind the tip
        and turns by half the opening about the tip's y axis (plain floats: two markers, numpy would cost more)."""
        w, x, y, z = _unit(quat)
        r = _rotation_rows((w, x, y, z))
        half = max(jaw, 0.0) / 2
        c, s = math.cos(half / 2), math.sin(half / 2)
        rows = []
        for sign in (1.0, -1.0):
            local = (sign * math.sin(half) * JAW_LENGTH / 2, 0.0, -JAW_LENGTH + math.cos(half) * JAW_LENGTH / 2)
            position = [float(tip[i]) + r[i][0] * local[0] + r[i][2] * local[2] for i in range(3)]
            by = sign * s  # q * (c, 0, by, 0)
            qw, qx, qy, qz = w * c - y * by, x * c - z * by, y * c + w * by, z * c + x * by
            rows.append(position + [qx, qy, qz, qw])
        return np.array(rows)
