"""The scene markers' per-process caches and in-place patching (store/markers.py): the geometry is
made once per distinct model (its content, not the model object), the layout once per distinct set
of markers, and every MarkerArray a SceneMarkers writes is the bytes rosbags serializes for the same
markers, as the objects present change and come back."""

from __future__ import annotations

import struct

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from sufia.store import markers as mk  # noqa: E402

XML = """<mujoco><worldbody><geom type='plane' size='1 1 0.1'/>
  <geom name='pad' type='box' size='0.05 0.04 {pad_half_height}' pos='0 0 0.002' rgba='0.9 0.5 0.5 1'/>
  <body name='needle' pos='0 0 0.1'><freejoint/><geom type='capsule' size='0.001 0.01' pos='0.01 0 0'/>
    <geom type='box' size='0.002 0.002 0.002' pos='0 0.01 0' euler='0 0 30'/></body>
  <body name='tube' pos='0.02 0 0.1'><freejoint/><geom type='cylinder' size='0.002 0.01'/></body>
</worldbody></mujoco>"""
OBJECTS = b'{"needle": "needle", "tube": "tube"}'


def _scene(pad_half_height: float = 0.001) -> tuple[object, dict[str, bytes]]:
    xml = XML.format(pad_half_height=pad_half_height)
    return mujoco.MjModel.from_xml_string(xml), {"scene.xml": xml.encode(), "scene_objects.json": OBJECTS}


def test_geometry_is_made_once_per_distinct_model_content():
    model, attachments = _scene()
    first = mk.SceneMarkers.from_scene(model, attachments).geometry
    recompiled, _ = _scene()  # another model object, the same content
    assert mk.SceneMarkers.from_scene(recompiled, attachments).geometry is first
    assert not first.static_rows.flags.writeable and not first.objects["needle"][1].flags.writeable

    taller, _ = _scene(pad_half_height=0.003)  # one geom size changed: not the cached geometry
    geometry = mk.SceneMarkers.from_scene(taller, attachments).geometry
    assert geometry is not first
    pad_scales = [g.scale for g in geometry.static if g.kind == mk.CUBE and g.rgba[0] == pytest.approx(0.9)]
    assert pad_scales == [pytest.approx((0.1, 0.08, 0.006))]

    only_needle = dict(attachments, **{"scene_objects.json": b'{"needle": "needle"}'})  # the objects are in the key
    assert set(mk.SceneMarkers.from_scene(model, only_needle).geometry.objects) == {"needle"}


def test_layout_is_shared_for_equal_markers_and_tells_signed_zeros_apart():
    entries = [(("a", 0, mk.CUBE, (0.7, 0.7, 0.8, 1.0)), (0.1, 0.2, 0.0))]
    assert mk._Layout.of(list(entries)) is mk._Layout.of(list(entries))
    negative = [(("a", 0, mk.CUBE, (0.7, 0.7, 0.8, 1.0)), (0.1, 0.2, -0.0))]  # equal floats, other bytes
    pose, stamp = (0.1, 0.2, 0.3, 0.0, 0.0, 0.0, 1.0), (1_797_148_800, 5)
    for layout_entries in (entries, negative):
        (key, scale), = layout_entries
        expected = mk.serialize_markers([mk._marker(*key, pose, scale, stamp)])
        assert mk._Layout.of(layout_entries).message(stamp, np.array([pose])) == expected


def _expected(markers: mk.SceneMarkers, log_time_ns: int, poses: dict, arms: dict) -> bytes:
    """rosbags' bytes for the markers ``message`` should write, from the same rows."""
    stamp = (log_time_ns // 1_000_000_000, log_time_ns % 1_000_000_000)
    geometry = markers.geometry
    rows = [(g, tuple(row)) for g, row in zip(geometry.static, geometry.static_rows)]
    for name, (members, _p, _q) in geometry.objects.items():
        if name in poses:
            world_p, world_q = markers._object_rows(name, *poses[name])
            rows += [(g, (*p, *q[1:], q[0])) for g, p, q in zip(members, world_p, world_q)]
    out = [mk._marker(g.ns, g.marker_id, g.kind, g.rgba, pose, g.scale, stamp) for g, pose in rows]
    for arm in sorted(arms):
        (jaws,) = markers._jaw_rows(*arms[arm])
        out += [mk._marker(f"{arm}_jaws", side, mk.CUBE, mk.JAW_RGBA, tuple(jaws[side]),
                           (mk.JAW_SIZE[0], mk.JAW_SIZE[1], mk.JAW_LENGTH), stamp) for side in (0, 1)]
    return mk.serialize_markers(out)


def test_messages_are_rosbags_bytes_as_objects_come_and_go():
    model, attachments = _scene()
    markers = mk.SceneMarkers.from_scene(model, attachments)
    rng = np.random.default_rng(11)

    def pose():
        q = rng.normal(size=4)
        return rng.normal(size=3) * 0.01, q / np.linalg.norm(q)

    needle, moved, tube, tip = pose(), pose(), pose(), pose()
    arms: dict = {}
    # object sets change (tube gone and back, an arm appears), objects rest, move and return
    sequence = [({"needle": needle, "tube": tube}, 0.2), ({"needle": needle}, 0.2), ({"needle": moved}, None),
                ({"needle": moved, "tube": tube}, 0.4), ({"needle": needle, "tube": tube}, 0.4),
                ({"needle": needle, "tube": tube}, 0.4), ({"tube": tube}, -0.1), ({}, 0.0)]
    for n, (poses, jaw) in enumerate(sequence):
        if jaw is not None:
            markers.arm_state("PSM1", tip[0], tip[1], jaw)
            arms["PSM1"] = (np.asarray(tip[0]), np.asarray(tip[1]), float(jaw))
        log_time = 1_797_148_800 * 10**9 + 20_000_000 * n
        assert markers.message(log_time, poses) == _expected(markers, log_time, poses, arms), n


def test_a_run_of_messages_made_at_once_is_the_messages_made_one_by_one():
    """SceneMarkers.messages (the recorder's held runs) against message() per item, as objects come and go,
    rest and move, and the arm appears, moves and opens its jaw."""
    model, attachments = _scene()
    one_by_one, at_once = (mk.SceneMarkers.from_scene(model, attachments) for _ in range(2))
    rng = np.random.default_rng(12)

    def pose():
        q = rng.normal(size=4)
        return rng.normal(size=3) * 0.01, q / np.linalg.norm(q)

    needle, tube, tips, items, expected = pose(), pose(), {}, [], []
    for n in range(120):
        if n % 3 == 1:
            tip, jaw = pose(), float(rng.choice([0.0, -0.0, -0.2, 0.3, 0.6]))  # signed zeros give other bytes
            one_by_one.arm_state("PSM1", *tip, jaw)
            tips = {"PSM1": (np.asarray(tip[0]), np.asarray(tip[1]), jaw)}
        needle = pose() if n % 4 == 0 else needle
        tube = pose() if n % 7 == 0 else tube
        poses = {"needle": needle} if (n // 30) % 2 else {"needle": needle, "tube": tube}
        log_time = 1_797_148_800 * 10**9 + 20_000_000 * n
        expected.append(one_by_one.message(log_time, poses))
        items.append((log_time, poses, tips))
    made = [data for start in range(0, len(items), 17) for data in at_once.messages(items[start:start + 17])]
    assert made == expected


def test_stamp_seconds_beyond_int32_raise_instead_of_wrapping():
    model, attachments = _scene()
    markers = mk.SceneMarkers.from_scene(model, attachments)
    with pytest.raises(struct.error):
        markers.message(2**31 * 10**9, {})
    with pytest.raises(struct.error):
        markers.messages([(2**31 * 10**9, {}, {})])
