"""The MoveBench object pool: nine YCB items as primitive shapes (SPEC §6).

ManiSkill fetches YCB meshes from the internet at run time, which this project must
not do (SPEC §8), so every item is a box, an upright cylinder or a sphere with the
published size and mass. Sizes are the full extents in metres, in the object's own
frame with z up as it rests on the table.

Graspability: the gripper closes top-down across the object's narrower horizontal
side (the oracle aligns the jaw with the object's yaw). The xArm gripper opens 86 mm;
we keep an 11 mm clearance for approach error, so an object whose narrowest
horizontal extent exceeds ``MAX_GRASP_WIDTH_M`` = 75 mm is scaled down uniformly
until it fits. Only the tuna fish can (d 85 mm) is affected: grasping it across its
33 mm height would need a side grasp with the can tipped over, which a top-down
pick task does not ask for, so it is scaled by 75/85 to d 75 x h 29 mm (mass kept).
The baseball (d 75) sits exactly at the bound and is not scaled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np

Shape = Literal["box", "cylinder", "sphere"]

GRIPPER_OPENING_M = 0.086
"""Full opening of the xArm parallel gripper (m), SPEC §6."""
MAX_GRASP_WIDTH_M = 0.075
"""Largest object width across the jaw we accept (m): 86 mm opening minus clearance."""


@dataclass(frozen=True)
class ObjectSpec:
    """One pickable object.

    Attributes
    ----------
    name:
        Name used in the instruction ``"Pick up the {name}."``.
    ycb_id:
        YCB identifier of the item this primitive stands for.
    shape:
        ``"box"``, ``"cylinder"`` (axis vertical) or ``"sphere"``.
    published_size_m:
        Published extents (m) before any scaling: box ``(x, y, z)``, cylinder
        ``(diameter, height)``, sphere ``(diameter,)``.
    mass_kg:
        Mass (kg), set exactly on the simulated body (with the solid's inertia).
    color_rgba:
        Render colour, RGBA in [0, 1].
    scale:
        Uniform scale applied to ``published_size_m`` (1 unless too wide to grasp).
    """

    name: str
    ycb_id: str
    shape: Shape
    published_size_m: tuple[float, ...]
    mass_kg: float
    color_rgba: tuple[float, float, float, float]
    scale: float = field(default=1.0)

    @property
    def size_m(self) -> tuple[float, ...]:
        """Extents after scaling (m), same layout as ``published_size_m``."""
        return tuple(self.scale * s for s in self.published_size_m)

    @property
    def half_extents_m(self) -> np.ndarray:
        """Half extents of the axis-aligned bounding box in the object frame (3,), m."""
        s = self.size_m
        if self.shape == "box":
            return 0.5 * np.array(s)
        if self.shape == "cylinder":
            return 0.5 * np.array([s[0], s[0], s[1]])
        return 0.5 * np.array([s[0], s[0], s[0]])

    @property
    def rest_height_m(self) -> float:
        """Height of the object's centre above the table when resting (m)."""
        return float(self.half_extents_m[2])

    @property
    def grasp_width_m(self) -> float:
        """Width across the jaw for a top-down grasp on the narrower side (m)."""
        return float(2.0 * min(self.half_extents_m[0], self.half_extents_m[1]))

    @property
    def volume_m3(self) -> float:
        s = self.size_m
        if self.shape == "box":
            return float(s[0] * s[1] * s[2])
        if self.shape == "cylinder":
            return float(np.pi * (s[0] / 2) ** 2 * s[1])
        return float(4.0 / 3.0 * np.pi * (s[0] / 2) ** 3)

    @property
    def density_kgpm3(self) -> float:
        return self.mass_kg / self.volume_m3

    @property
    def principal_inertia_kgm2(self) -> np.ndarray:
        """Diagonal inertia about the centre (3,), kg m^2, of the solid primitive."""
        m, s = self.mass_kg, self.size_m
        if self.shape == "box":
            x, y, z = s
            return m / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])
        if self.shape == "cylinder":  # axis along z
            r, h = s[0] / 2, s[1]
            side = m * (3 * r * r + h * h) / 12.0
            return np.array([side, side, 0.5 * m * r * r])
        r = s[0] / 2
        return np.full(3, 0.4 * m * r * r)

    @property
    def yaw_symmetry_rad(self) -> float:
        """Smallest yaw rotation mapping the grasp geometry onto itself (rad).

        pi/2 for a square box, pi for a rectangular one, 0 (any yaw) for round ones.
        """
        if self.shape != "box":
            return 0.0
        sx, sy = self.size_m[0], self.size_m[1]
        return np.pi / 2 if np.isclose(sx, sy) else np.pi


def _fit_scale(shape: Shape, size_m: tuple[float, ...]) -> float:
    """Uniform scale so that the narrow horizontal side fits ``MAX_GRASP_WIDTH_M``."""
    width = min(size_m[0], size_m[1]) if shape == "box" else size_m[0]
    return min(1.0, MAX_GRASP_WIDTH_M / width)


def _spec(name, ycb_id, shape, size_mm, mass_g, color) -> ObjectSpec:
    size_m = tuple(s / 1000.0 for s in size_mm)
    return ObjectSpec(
        name=name,
        ycb_id=ycb_id,
        shape=shape,
        published_size_m=size_m,
        mass_kg=mass_g / 1000.0,
        color_rgba=color,
        scale=_fit_scale(shape, size_m),
    )


OBJECTS: tuple[ObjectSpec, ...] = (
    _spec("rubik's cube", "077", "box", (57, 57, 57), 100, (0.9, 0.1, 0.1, 1)),
    _spec("foam brick", "061", "box", (50, 75, 50), 28, (0.85, 0.2, 0.15, 1)),
    _spec("tomato soup can", "005", "cylinder", (66, 101), 349, (0.8, 0.1, 0.1, 1)),
    _spec("tuna fish can", "007", "cylinder", (85, 33), 171, (0.2, 0.35, 0.8, 1)),
    _spec("gelatin box", "009", "box", (89, 73, 28), 97, (0.9, 0.75, 0.1, 1)),
    _spec("lego brick", "073-a", "box", (64, 32, 24), 10, (0.1, 0.6, 0.2, 1)),
    _spec("baseball", "055", "sphere", (75,), 148, (0.95, 0.95, 0.9, 1)),
    _spec("jar", "070-a", "cylinder", (55, 70), 150, (0.6, 0.8, 0.9, 1)),
    _spec("wood block", "070-b", "box", (25, 25, 25), 11, (0.7, 0.5, 0.3, 1)),
)
"""The pool, in a fixed order (episode randomisation draws an index into it)."""

OBJECT_NAMES: tuple[str, ...] = tuple(o.name for o in OBJECTS)


def object_by_name(name: str) -> ObjectSpec:
    """Look an object up by its instruction name; ``ValueError`` lists the names."""
    for spec in OBJECTS:
        if spec.name == name:
            return spec
    raise ValueError(f"object name {name!r} is not in the pool; expected one of {OBJECT_NAMES}")


def instruction(spec: ObjectSpec) -> str:
    """The language instruction of an episode with this object (SPEC §6)."""
    return f"Pick up the {spec.name}."


def build_actor(scene, spec: ObjectSpec, name: str, initial_pose=None):
    """Build ``spec`` in a ManiSkill scene as a *dynamic* actor.

    Built dynamic on purpose (SPEC §9): ManiSkill caches the body type at build time,
    and an actor built kinematic reports zero velocity forever. The environment flips
    ``body.kinematic`` to drive it. SAPIEN cylinders lie along their local x axis, so
    the cylinder shape is rotated to stand upright in the actor frame.
    """
    import sapien

    builder = scene.create_actor_builder()
    material = sapien.render.RenderMaterial(base_color=list(spec.color_rgba))
    density = spec.density_kgpm3
    s = spec.size_m
    if spec.shape == "box":
        half = [s[0] / 2, s[1] / 2, s[2] / 2]
        builder.add_box_collision(half_size=half, density=density)
        builder.add_box_visual(half_size=half, material=material)
    elif spec.shape == "cylinder":
        upright = sapien.Pose(q=[np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])  # x -> z
        builder.add_cylinder_collision(
            pose=upright, radius=s[0] / 2, half_length=s[1] / 2, density=density
        )
        builder.add_cylinder_visual(
            pose=upright, radius=s[0] / 2, half_length=s[1] / 2, material=material
        )
    elif spec.shape == "sphere":
        builder.add_sphere_collision(radius=s[0] / 2, density=density)
        builder.add_sphere_visual(radius=s[0] / 2, material=material)
    else:  # pragma: no cover - ObjectSpec.shape is a Literal
        raise ValueError(f"unknown shape {spec.shape!r}")
    # Exact mass and inertia: PhysX meshes the cylinder and sphere, so density alone
    # would give a slightly lighter polygonal solid.
    builder.set_mass_and_inertia(spec.mass_kg, sapien.Pose(), spec.principal_inertia_kgm2.tolist())
    if initial_pose is not None:
        builder.set_initial_pose(initial_pose)
    return builder.build(name=name)
