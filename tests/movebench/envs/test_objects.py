"""The nine-object pool (SPEC §6): sizes, masses, graspability, lookup."""

from __future__ import annotations

import numpy as np
import pytest

from movebench.envs.objects import (
    GRIPPER_OPENING_M,
    MAX_GRASP_WIDTH_M,
    OBJECT_NAMES,
    OBJECTS,
    instruction,
    object_by_name,
)

PUBLISHED = {  # SPEC §6: name -> (shape, size mm, mass g)
    "rubik's cube": ("box", (57, 57, 57), 100),
    "foam brick": ("box", (50, 75, 50), 28),
    "tomato soup can": ("cylinder", (66, 101), 349),
    "tuna fish can": ("cylinder", (85, 33), 171),
    "gelatin box": ("box", (89, 73, 28), 97),
    "lego brick": ("box", (64, 32, 24), 10),
    "baseball": ("sphere", (75,), 148),
    "jar": ("cylinder", (55, 70), 150),
    "wood block": ("box", (25, 25, 25), 11),
}


def test_pool_matches_the_spec_table():
    assert len(OBJECTS) == 9 and set(OBJECT_NAMES) == set(PUBLISHED)
    for spec in OBJECTS:
        shape, size_mm, mass_g = PUBLISHED[spec.name]
        assert spec.shape == shape
        np.testing.assert_allclose(np.array(spec.published_size_m) * 1000, size_mm)
        assert spec.mass_kg == pytest.approx(mass_g / 1000)


def test_every_object_fits_the_jaw_and_only_the_tuna_can_is_scaled():
    for spec in OBJECTS:
        assert spec.grasp_width_m <= MAX_GRASP_WIDTH_M + 1e-12 < GRIPPER_OPENING_M
    scaled = {s.name: s.scale for s in OBJECTS if s.scale != 1.0}
    assert scaled == {"tuna fish can": pytest.approx(75 / 85)}
    tuna = object_by_name("tuna fish can")
    np.testing.assert_allclose(tuna.size_m, (0.075, 0.033 * 75 / 85))


@pytest.mark.parametrize("spec", OBJECTS, ids=lambda s: s.name)
def test_density_reproduces_the_mass(spec):
    assert spec.density_kgpm3 * spec.volume_m3 == pytest.approx(spec.mass_kg)
    assert spec.rest_height_m == pytest.approx(spec.half_extents_m[2])


def test_yaw_symmetry():
    assert object_by_name("rubik's cube").yaw_symmetry_rad == pytest.approx(np.pi / 2)
    assert object_by_name("lego brick").yaw_symmetry_rad == pytest.approx(np.pi)
    assert object_by_name("baseball").yaw_symmetry_rad == 0.0


def test_instruction_and_lookup():
    assert instruction(object_by_name("jar")) == "Pick up the jar."
    with pytest.raises(ValueError, match="not in the pool"):
        object_by_name("banana")
