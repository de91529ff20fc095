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
a trial, so rosbags serializes the array once with a distinct sentinel stamp and pose per marker
to find where they are; each message patches only the stamps and the changed poses in place, in
a copy of that template, with numpy (byte-equal to rosbags, tested). Two per-process caches skip
work that depends only on the scene: its geometry, per model content (the sha256 of its binary)
and objects, and the layouts, per set of markers; they are immutable, each SceneMarkers patches
its own copies. The poses are computed for all of an object's geoms at once, and not again while
an object's (or an arm's) input is unchanged.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import struct
import threading
from collections import OrderedDict
from collections.abc import Callable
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


_ARM = "\0"  # prefix of an arm's name among the objects' names (kept rows, patch targets)
Tips = tuple[np.ndarray, np.ndarray, float]  # an arm's tip position, quaternion (wxyz) and jaw angle
Rows = tuple[np.ndarray, ...]  # float64 pose values of an object's or an arm's markers, one array per patch target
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
    """A whole MarkerArray whose markers keep their order and sizes: later messages patch stamps and poses.

    Each marker's stamp and pose sit at fixed offsets of the template; CDR aligns them (relative to the
    body after the 4-byte encapsulation header) to 4 and 8 bytes, which _Patch relies on."""

    template: bytes
    stamps: tuple[int, ...]  # byte offset of each marker's header stamp (int32 sec, uint32 nanosec)
    poses: tuple[int, ...]  # byte offset of each marker's pose (7 float64), in marker order

    @classmethod
    def of(cls, entries: list[tuple[MarkerKey, tuple]]) -> _Layout:
        """The layout of these markers: made once per distinct ``entries`` in this process (_LAYOUTS)."""
        key = tuple((ns, marker_id, kind, _floats(rgba), _floats(scale)) for (ns, marker_id, kind, rgba), scale in entries)
        return _LAYOUTS.get(key, lambda: cls._serialized(entries))

    @classmethod
    def _serialized(cls, entries: list[tuple[MarkerKey, tuple]]) -> _Layout:
        """Serialize the array once with a distinct sentinel stamp and pose per marker, and find them."""
        sentinels = [(tuple((8 * i + k + 1) * 1e-300 for k in range(7)), (_SENTINEL_SEC, i)) for i in range(len(entries))]
        template = serialize_markers([_marker(*key, pose, scale, stamp)
                                      for (key, scale), (pose, stamp) in zip(entries, sentinels)])
        stamps = [template.index(_STAMP.pack(*stamp)) for _pose, stamp in sentinels]
        poses = [template.index(_POSE.pack(*pose)) for pose, _stamp in sentinels]
        fields = sorted([(at, _STAMP.size) for at in stamps] + [(at, _POSE.size) for at in poses])
        if any(at < previous + size for (previous, size), (at, _size) in itertools.pairwise(fields)):
            raise ValueError("marker template fields overlap")
        if any(at % 4 for at in stamps) or any(at % 8 != 4 for at in poses):
            raise ValueError("marker template fields are not CDR-aligned")
        return cls(template, tuple(stamps), tuple(poses))

    def message(self, stamp: tuple[int, int], poses: np.ndarray) -> bytes:
        patch = _Patch(self)
        patch.stamp(stamp)
        patch.rows(slice(None), poses)
        return patch.data()


class _Patch:
    """One writable copy of a layout's template, its stamps and pose rows patched in place by numpy.

    The copy starts 4 bytes into an 8-aligned buffer, so the CDR body is 8-aligned: the poses are rows
    of a float64 view and the stamps pairs of a uint32 view (the template's other bytes stay as they are).
    Values are written with ``put`` at flat positions (a fancy-index assignment costs several times more)."""

    def __init__(self, layout: _Layout) -> None:
        size = len(layout.template)
        self._buffer = np.zeros(4 + size + 8, np.uint8)  # 8 spare bytes: the views below never run past it
        self._buffer[4:4 + size] = np.frombuffer(layout.template, np.uint8)
        self._size = size
        self._f64 = self._buffer[8:8 + 8 * (size // 8)].view("<f8")  # element i: template bytes 4 + 8 i
        self._u32 = self._buffer[:4 * (size // 4 + 1)].view("<u4")  # element i: template bytes 4 i - 4
        # marker i's pose row: float64 positions pose_index[i] (x y z qx qy qz qw)
        self.pose_index = (np.array(layout.poses, dtype=np.intp)[:, None] - 4) // 8 + np.arange(7)
        self._stamp_index = ((np.array(layout.stamps, dtype=np.intp)[:, None] + 4) // 4 + np.arange(2)).ravel()

    def stamp(self, stamp: tuple[int, int]) -> None:
        """Every marker's header stamp (put repeats the pair); struct checks the ranges."""
        self._u32.put(self._stamp_index, np.frombuffer(_STAMP.pack(*stamp), "<u4"))

    def rows(self, markers: slice, rows: Any) -> None:
        """Pose rows (x y z qx qy qz qw) of the markers at ``markers``."""
        positions, values = self.pose_index[markers].ravel(), np.asarray(rows, dtype=np.float64)
        if values.size != positions.size:  # put would repeat or drop values
            raise ValueError(f"{values.size} pose values for {positions.size // 7} markers")
        self._f64.put(positions, values)

    def data(self) -> bytes:
        return self._buffer[4:4 + self._size].tobytes()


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
    w, x, y, z = np.asarray(q, dtype=np.float64).tolist()  # the floats float(v) gives, without a loop
    n = math.sqrt(w * w + x * x + y * y + z * z)
    return w / n, x / n, y / n, z / n


def _unit_rows(quats: np.ndarray) -> np.ndarray:
    """_unit of each (T, 4) row, as its four (T,) components: the same floats, and a zero quaternion raises
    ZeroDivisionError as _unit does (NaN and infinity go through quietly, as in Python's floats)."""
    w, x, y, z = quats.T
    with np.errstate(all="ignore"):
        n = np.sqrt(w * w + x * x + y * y + z * z)
        if not n.all():
            raise ZeroDivisionError("float division by zero")
        return np.stack([w / n, x / n, y / n, z / n])


def _rotation(q: tuple[float, float, float, float]) -> np.ndarray:
    return np.array(_rotation_rows(q))


def _rotation_rows(q: tuple[float, float, float, float]) -> tuple[tuple[float, float, float], ...]:
    """The rotation matrix of unit quaternion ``q`` (wxyz) as rows of floats."""
    w, x, y, z = q
    return ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
            (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
            (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))


@dataclass(frozen=True, eq=False)
class SceneGeometry:
    """What a scene's markers need of its geoms, derived once per distinct scene (arrays read-only)."""

    static: tuple[MarkerGeom, ...]  # geoms static in world, first in every MarkerArray
    static_rows: np.ndarray  # their pose rows (x y z, qx qy qz qw)
    objects: dict[str, tuple[tuple[MarkerGeom, ...], np.ndarray, np.ndarray]]  # object: geoms, offsets p and q (wxyz)

    @classmethod
    def of(cls, geoms: list[MarkerGeom]) -> SceneGeometry:
        """Static geoms, their pose rows, and each object's geoms with their offsets from the object."""
        static = tuple(g for g in geoms if g.body is None)
        objects = {}
        for name in dict.fromkeys(g.body for g in geoms if g.body is not None):  # objects in order of appearance
            members = tuple(g for g in geoms if g.body == name)
            objects[name] = (members, _read_only(np.array([g.offset[:3, 3] for g in members])),
                             _read_only(np.array([_quat_wxyz_of(g.offset[:3, :3]) for g in members])))
        for g in geoms:
            g.offset.flags.writeable = False
        return cls(static, _read_only(np.array([_pose_of(g.offset) for g in static]).reshape(-1, 7)),
                   objects)

    @classmethod
    def from_scene(cls, model, objects: dict[str, str]) -> SceneGeometry:
        """The geometry of a compiled scene, made once per distinct model (its binary's sha256) and ``objects``."""
        import mujoco

        binary = np.empty(mujoco.mj_sizeModel(model), np.uint8)
        mujoco.mj_saveModel(model, None, binary)
        key = (hashlib.sha256(binary.data).digest(), tuple(objects.items()))
        return _GEOMETRIES.get(key, lambda: cls.of(scene_geoms(model, objects)))


def _read_only(array: np.ndarray) -> np.ndarray:
    array.flags.writeable = False
    return array


class _Cache:
    """A small least-recently-used cache shared by the recorders of this process (writer threads too)."""

    def __init__(self, size: int) -> None:
        self._size = size
        self._items: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: Any, make: Callable[[], Any]) -> Any:
        with self._lock:
            if key in self._items:
                self._items.move_to_end(key)
                return self._items[key]
        value = make()  # outside the lock: two threads may both make it, and either copy is the same
        with self._lock:
            self._items[key] = value
            while len(self._items) > self._size:
                self._items.popitem(last=False)
        return value

    def clear(self) -> None:
        with self._lock:
            self._items.clear()


_GEOMETRIES = _Cache(64)
_LAYOUTS = _Cache(256)


def _floats(values: tuple) -> bytes:
    """Float values as their exact bytes, for cache keys (0.0 and -0.0 are equal but serialize differently)."""
    return struct.pack(f"<{len(values)}d", *values)


class SceneMarkers:
    """MarkerArray messages for one trial's scene; ``message`` is called with every ObjectPoses."""

    def __init__(self, geometry: SceneGeometry) -> None:
        self.geometry = geometry
        self._tips: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
        self._patches: dict[tuple[tuple[str, ...], tuple[str, ...]], _ScenePatch] = {}
        # The last rows computed per object and per arm, by their input's bytes: an object at rest (most of
        # them, most of the time) is not computed again, and the same inputs give the same rows.
        self._last_rows: dict[str, tuple[bytes, Rows]] = {}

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
        return cls(SceneGeometry.from_scene(model, objects))

    def arm_state(self, arm: str, tip_position: np.ndarray, tip_quaternion: np.ndarray, jaw_angle: float) -> None:
        self._tips[arm] = (np.asarray(tip_position, dtype=np.float64), np.asarray(tip_quaternion, dtype=np.float64),
                           float(jaw_angle))

    def message(self, log_time_ns: int, poses: dict[str, tuple[np.ndarray, np.ndarray]]) -> bytes:
        """Static geoms, each object's geoms at the object's pose, and each arm's two jaws."""
        present = tuple(name for name in self.geometry.objects if name in poses)
        arms = tuple(sorted(self._tips))
        patch = self._patches.get((present, arms))
        if patch is None:  # which markers there are changes rarely: laid out once for each set
            patch = self._patches[(present, arms)] = _ScenePatch(self.geometry, present, arms)
        patch.stamp((log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000))
        for name in present:
            position, quat = poses[name]
            key = np.asarray(position, dtype=np.float64).tobytes() + np.asarray(quat, dtype=np.float64).tobytes()
            patch.write(name, self._kept_rows(name, key, self._object_rows, name, position, quat))
        for arm in arms:
            tip, quat, jaw = self._tips[arm]
            key = tip.tobytes() + quat.tobytes() + _F64.pack(jaw)
            patch.write(_ARM + arm, self._kept_rows(_ARM + arm, key, self._jaw_rows, tip, quat, jaw))
        return patch.data()

    def messages(self, items: list[tuple[int, dict[str, tuple[np.ndarray, np.ndarray]], dict[str, Tips]]]) -> list[bytes]:
        """``message(log_time_ns, poses)`` of each (log_time_ns, poses, tips) in order, ``tips`` the arm states
        (arm_state's values, arm -> (tip, quat, jaw)) it follows: the same bytes. A run of items with one set
        of markers is laid out and filled at once, its objects' rows computed for the whole run in one numpy
        pass (the same float operations, in the same order, as _object_rows)."""
        out: list[bytes] = []
        sets = [(tuple(name for name in self.geometry.objects if name in poses), tuple(sorted(tips)))
                for _, poses, tips in items]
        start = 0
        with np.errstate(all="ignore"):  # Python's floats do not warn of NaN and infinity either
            for key, run in itertools.groupby(sets):
                count = sum(1 for _ in run)
                out += self._run_messages(key, items[start:start + count])
                start += count
        return out

    def _run_messages(self, key: tuple[tuple[str, ...], tuple[str, ...]], items: list) -> list[bytes]:
        present, arms = key
        patch = self._patches.get(key)
        if patch is None:
            patch = self._patches[key] = _ScenePatch(self.geometry, present, arms)
        stamps = np.frombuffer(b"".join([_STAMP.pack(t // 1_000_000_000, t % 1_000_000_000) for t, _, _ in items]),
                               "<u4").reshape(-1, 2)  # struct checks the ranges, as message() does
        rows = patch.run(len(items))
        rows.stamps(stamps)
        for name in present:
            positions = np.array([poses[name][0] for _, poses, _ in items], dtype=np.float64)
            quats = np.array([poses[name][1] for _, poses, _ in items], dtype=np.float64)
            rows.write(name, self._object_rows_run(name, positions, quats))
        for arm in arms:
            rows.write(_ARM + arm, (self._jaw_rows_run([tips[arm] for _, _, tips in items]),))
        return rows.data()

    @staticmethod
    def _jaw_rows_run(tips: list[Tips]) -> np.ndarray:
        """_jaw_rows of each (tip, quat, jaw): (T, 2, 7), each value the float _jaw_rows computes (its trigonometry
        with math, per item; the rest elementwise numpy, the same IEEE operations in the same order)."""
        tip = np.array([t[0] for t in tips], dtype=np.float64)
        w, x, y, z = _unit_rows(np.array([t[1] for t in tips], dtype=np.float64))
        trig = []
        for _, _, jaw in tips:
            half = max(jaw, 0.0) / 2
            trig.append((math.cos(half / 2), math.sin(half / 2), math.sin(half), math.cos(half)))
        c, s, sin_half, cos_half = np.array(trig, dtype=np.float64).T
        r00, r02 = 1 - 2 * (y * y + z * z), 2 * (x * z + y * w)
        r10, r12 = 2 * (x * y + z * w), 2 * (y * z - x * w)
        r20, r22 = 2 * (x * z - y * w), 1 - 2 * (x * x + y * y)
        local_z = -JAW_LENGTH + cos_half * JAW_LENGTH / 2
        sides = []
        for sign in (1.0, -1.0):
            local_x = sign * sin_half * JAW_LENGTH / 2
            by = sign * s
            sides.append(np.stack([tip[:, 0] + r00 * local_x + r02 * local_z, tip[:, 1] + r10 * local_x + r12 * local_z,
                                   tip[:, 2] + r20 * local_x + r22 * local_z,
                                   x * c - z * by, y * c + w * by, z * c + x * by, w * c - y * by], axis=-1))
        return np.stack(sides, axis=1)

    def _object_rows_run(self, name: str, positions: np.ndarray, quats: np.ndarray) -> Rows:
        """_object_rows of each (position, quat) row: (T, n, 3) positions and (T, n, 4) wxyz orientations, each
        value what _object_rows computes (elementwise numpy is the same IEEE arithmetic as _unit's floats, and a
        stacked matmul runs the same product per item)."""
        _members, offset_p, offset_q = self.geometry.objects[name]
        w, x, y, z = _unit_rows(quats)
        rotation = np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
                             2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
                             2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], axis=-1).reshape(-1, 3, 3)
        left = np.stack([w, -x, -y, -z, x, w, -z, y, y, z, w, -x, z, -y, x, w], axis=-1).reshape(-1, 4, 4)
        world_p = offset_p @ rotation.transpose(0, 2, 1)
        world_p += positions[:, None, :]
        return world_p, offset_q @ left.transpose(0, 2, 1)

    def _kept_rows(self, name: str, key: bytes, compute: Callable[..., Rows], *args: Any) -> Rows:
        """The rows last computed for ``name`` if its input bytes ``key`` are unchanged, else ``compute(*args)``."""
        kept = self._last_rows.get(name)
        if kept is None or kept[0] != key:
            kept = self._last_rows[name] = (key, compute(*args))
        return kept[1]

    def _object_rows(self, name: str, position: np.ndarray, quat: np.ndarray) -> Rows:
        """(positions, wxyz orientations) of an object's geoms, the object at ``position``, ``quat`` (wxyz)."""
        _members, offset_p, offset_q = self.geometry.objects[name]
        q = _unit(quat)
        world_p = offset_p @ _rotation(q).T
        world_p += np.asarray(position)  # in place: the same sums, one array fewer
        return world_p, offset_q @ _left_matrix(q).T  # q * offset, row by row

    @staticmethod
    def _jaw_rows(tip: np.ndarray, quat: np.ndarray, jaw: float) -> Rows:
        """The two jaws' pose rows (x y z qx qy qz qw). Tip site: z out of the jaws, x the closing direction;
        each jaw pivots JAW_LENGTH behind the tip and turns by half the opening about the tip's y axis (plain
        floats: two markers, numpy would cost more)."""
        w, x, y, z = _unit(quat)
        r = _rotation_rows((w, x, y, z))
        tip_x, tip_y, tip_z = tip.tolist()
        half = max(jaw, 0.0) / 2
        c, s = math.cos(half / 2), math.sin(half / 2)
        sin_half, cos_half = math.sin(half), math.cos(half)
        rows = []
        for sign in (1.0, -1.0):
            local_x, local_z = sign * sin_half * JAW_LENGTH / 2, -JAW_LENGTH + cos_half * JAW_LENGTH / 2
            by = sign * s  # q * (c, 0, by, 0)
            rows.append([tip_x + r[0][0] * local_x + r[0][2] * local_z, tip_y + r[1][0] * local_x + r[1][2] * local_z,
                         tip_z + r[2][0] * local_x + r[2][2] * local_z,
                         x * c - z * by, y * c + w * by, z * c + x * by, w * c - y * by])
        return (np.array(rows),)


class _ScenePatch(_Patch):
    """The MarkerArray of one set of present objects and arms: static rows written once, then per message
    the stamps and the rows of objects and arms whose rows changed since they were last written here."""

    def __init__(self, geometry: SceneGeometry, present: tuple[str, ...], arms: tuple[str, ...]) -> None:
        entries = [((g.ns, g.marker_id, g.kind, g.rgba), g.scale) for g in geometry.static]
        for name in present:
            entries += [((g.ns, g.marker_id, g.kind, g.rgba), g.scale) for g in geometry.objects[name][0]]
        for arm in arms:
            entries += [((f"{arm}_jaws", side, CUBE, JAW_RGBA), (JAW_SIZE[0], JAW_SIZE[1], JAW_LENGTH)) for side in (0, 1)]
        super().__init__(_Layout.of(entries))
        start = len(geometry.static)
        self.rows(slice(0, start), geometry.static_rows)
        # float64 positions of each object's (positions, wxyz orientations) and of each arm's two jaw rows
        self._targets: dict[str, tuple[np.ndarray, ...]] = {}
        for name in present:
            index = self.pose_index[start:start + len(geometry.objects[name][0])]
            self._targets[name] = (index[:, :3].ravel(), index[:, [6, 3, 4, 5]].ravel())
            start += len(index)
        for arm in arms:
            self._targets[_ARM + arm] = (self.pose_index[start:start + 2].ravel(),)
            start += 2
        self._written: dict[str, Rows] = {}

    def write(self, name: str, rows: Rows) -> None:
        """The rows of object or arm ``name`` (the same rows object as last time is already in place)."""
        if self._written.get(name) is rows:
            return
        for positions, values in zip(self._targets[name], rows):
            self._f64.put(positions, values)
        self._written[name] = rows

    def run(self, count: int) -> _PatchRun:
        """``count`` copies of this patch's message, to fill at once (this patch's own copy is left as it is)."""
        return _PatchRun(self, count)


class _PatchRun:
    """``count`` MarkerArrays of one _ScenePatch's layout as the rows of one array, 8-aligned as in _Patch (a
    row's float64 element i + 1 is the patch's element i), filled column by column for the whole run."""

    def __init__(self, patch: _ScenePatch, count: int) -> None:
        size = patch._size
        self._size, self._targets = size, patch._targets
        self._stamp_index = patch._stamp_index
        width = -(-(4 + size) // 8) * 8
        self._buffer = np.empty((count, width), np.uint8)
        self._buffer[:, :4 + size] = patch._buffer[:4 + size]  # the static rows are in place; the rest is overwritten
        self._f64 = self._buffer.view("<f8")
        self._u32 = self._buffer.view("<u4")

    def stamps(self, stamps: np.ndarray) -> None:
        """Each message's (sec, nanosec) in every marker's header."""
        self._u32[:, self._stamp_index] = np.tile(stamps, len(self._stamp_index) // 2)

    def write(self, name: str, rows: Rows) -> None:
        """Object or arm ``name``'s rows of every message (arrays of a leading run axis)."""
        for positions, values in zip(self._targets[name], rows):
            self._f64[:, positions + 1] = values.reshape(len(values), -1)

    def data(self) -> list[bytes]:
        body = self._buffer[:, 4:4 + self._size]
        return [row.tobytes() for row in body]
