"""Needles N1-N5: sizes and shapes as documented, body origin at the bounding-box centre."""

import mujoco
import numpy as np
import pytest

from sufia.errors import UnknownName
from sufia.tasks.needles import NEEDLES, VARIANTS, needle_spec


def _compile(needle):
    spec = mujoco.MjSpec()
    needle.add_to(spec, "needle", (0, 0, 0.01), 0.7)
    return spec.compile()


def test_five_variants_three_semicircles_of_increasing_size():
    assert VARIANTS == ("N1", "N2", "N3", "N4", "N5")
    extents = {v: np.ptp(NEEDLES[v].points, axis=0) for v in VARIANTS}
    # Semicircles: the chord (y extent) is twice the x extent (the radius).
    for v in ("N1", "N2", "N3"):
        assert extents[v][1] == pytest.approx(2 * extents[v][0], rel=1e-6)
    assert extents["N2"][1] < extents["N1"][1] < extents["N3"][1]
    assert extents["N1"][1] == pytest.approx(0.030)


@pytest.mark.parametrize("variant", VARIANTS)
def test_each_needle_is_a_light_flat_capsule_chain_centred_on_its_box(variant):
    spec = needle_spec(variant)
    model = _compile(spec)
    body = model.body("needle").id
    assert 0.0005 <= model.body_subtreemass[body] <= 0.005  # a few grams at most
    assert np.all(spec.points[:, 2] == 0.0)
    assert np.allclose((spec.points.min(axis=0) + spec.points.max(axis=0)) / 2, 0.0, atol=1e-12)
    point, tangent = spec.point_at(0.5)
    assert np.linalg.norm(tangent) == pytest.approx(1.0)
    distances = np.linalg.norm(spec.points - point, axis=1)
    assert distances.min() < spec.length / len(spec.points)  # the midpoint lies on the wire


def test_irregular_needles_are_not_semicircles():
    for v in ("N4", "N5"):
        points = NEEDLES[v].points[:, :2]
        centre = points.mean(axis=0)
        radii = np.linalg.norm(points - centre, axis=1)
        assert radii.std() / radii.mean() > 0.1  # no common centre


def test_unknown_variant_lists_the_valid_ones():
    with pytest.raises(UnknownName, match="N1, N2, N3, N4, N5"):
        needle_spec("N0")
