"""Once per scene: geometry, normals, packing, the Embree scene, the material table and the
render plan (Prepared), reused for every frame of a turntable or a batch."""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from .. import config, mesh_cache
from ..accel import Accelerator, embreex_reason
from ..accel import build as build_accelerator
from ..scene.model import Material, Scene
from ..surface import PackedGeometry

if TYPE_CHECKING:
    from ..textures import ColorTable

F32 = np.float32


@dataclass(frozen=True)
class RenderPlan:
    """What a scene needs, decided once: every stage not listed costs nothing."""

    shadow_lights: tuple[int, ...]     # lights that cast shadow rays
    specular: bool                     # any material with a highlight
    two_sided: bool                    # any two-sided material
    smooth: bool                       # any object with interpolated normals
    lit: bool                          # any light at all (else: ambient only)
    gooch: bool = False                # any Gooch material (shading.gooch, after the rest)

    def describe(self) -> str:
        return (f"lights with shadow rays: {list(self.shadow_lights) or 'none'}; "
                f"highlights: {'yes' if self.specular else 'skipped'}; "
                f"two-sided lights: {'yes' if self.two_sided else 'skipped'}; "
                f"normal interpolation: {'yes' if self.smooth else 'skipped (all flat)'}; "
                f"direct lighting: {'yes' if self.lit else 'skipped (ambient only)'}"
                + ("; gooch tones: yes" if self.gooch else ""))


@dataclass(frozen=True)
class MaterialTable:
    """The scene's materials as arrays indexed by material number (0 = the default grey)."""

    diffuse: np.ndarray      # (K, 3) float32 c_r
    specular: np.ndarray     # (K, 3) float32 c_p
    exponent: np.ndarray     # (K,) float32 p
    phong: np.ndarray        # (K,) bool: Phong (else Blinn-Phong)
    two_sided: np.ndarray    # (K,) bool
    has_specular: np.ndarray  # (K,) bool

    @classmethod
    def from_materials(cls, materials) -> "MaterialTable":
        return cls(np.asarray([m.diffuse for m in materials], F32),
                   np.asarray([m.specular for m in materials], F32),
                   np.asarray([m.exponent for m in materials], F32),
                   np.asarray([m.highlight == "phong" for m in materials]),
                   np.asarray([m.two_sided for m in materials]),
                   np.asarray([m.has_specular for m in materials]))


@dataclass
class Prepared:
    """Everything about a scene that does not depend on the view: built once, reused by every
    frame of a turntable."""

    scene: Scene
    geometry: PackedGeometry
    accel: Accelerator
    materials: tuple[Material, ...]
    plan: RenderPlan
    setup_seconds: dict = field(default_factory=dict)
    table: MaterialTable | None = None
    colors: "ColorTable | None" = None     # textures.ColorTable: mesh colours and textures

    def __post_init__(self):
        if self.table is None:
            self.table = MaterialTable.from_materials(self.materials)

    def for_scene(self, scene: Scene) -> "Prepared":
        """This preparation with ``scene`` as its scene (itself if it is already): the same
        geometry under a new view, lights or image settings (turntables, CLI overrides,
        batches). The one way a Prepared is re-scened."""
        return self if self.scene is scene else replace(self, scene=scene)

    @property
    def per_hit_color(self) -> bool:
        """Whether c_r is looked up per hit (mesh colours, textures), not per material."""
        return self.colors is not None and self.colors.active


def prepare(scene: Scene) -> Prepared:
    """Build the scene's geometry, normals and Embree scene, and its render plan.

    Exact spheres are traced in closed form by the Embree 4 path's queries, in both pipelines;
    on the embreex ray path (no spheres) they are built as icospheres of
    config.EXACT_SPHERE_FALLBACK_SUBDIVISIONS (geometry.tessellated), and the ray path's
    description says so."""
    t0 = time.perf_counter()
    built = scene
    tessellate = any(o.exact for o in scene.objects) and embreex_reason() is not None
    if tessellate:
        from ..geometry import tessellated

        built = replace(scene, objects=tuple(tessellated(o) for o in scene.objects))
    key = mesh_cache.packed_key(built)
    hit = mesh_cache.read_packed(built, key) if key else None
    if hit is None:
        from ..geometry import build_meshes  # here: a hit needs no TriangleMesh

        meshes = build_meshes(built)
        t1 = time.perf_counter()
        materials, index = material_table(scene, meshes)
        geometry = PackedGeometry.from_meshes(meshes, index)
        if key:
            mesh_cache.write_packed(built, key, meshes, geometry)
    else:   # the packed geometry from the cache: no mesh is built or read (mesh_cache.PackedMesh)
        meshes, geometry = hit
        t1 = time.perf_counter()
        materials, _ = material_table(scene, meshes)
    t2 = time.perf_counter()
    accel = build_accelerator(meshes, geometry.origin, geometry.sphere_points())
    if tessellate:
        accel.description += (f"; exact spheres as icospheres of subdivisions "
                               f"{config.EXACT_SPHERE_FALLBACK_SUBDIVISIONS}")
    t3 = time.perf_counter()
    from ..textures import color_table

    colors = color_table(materials, meshes, geometry, scene.path)   # reads the textures
    t4 = time.perf_counter()
    # bincount, not np.unique: that imports numpy.ma (10-25 ms of a render's start-up)
    counts = np.bincount(geometry.face_material, minlength=len(materials))
    used = {materials[i] for i in np.flatnonzero(counts)}
    # Gooch tones replace the textbook model's colour and need no shadow rays: a scene of Gooch
    # materials only runs no light loop at all.
    lit = bool(scene.lights) and any(m.model != "gooch" for m in used)
    plan = RenderPlan(
        shadow_lights=tuple(i for i, light in enumerate(scene.lights) if light.shadows and lit),
        specular=lit and any(m.has_specular for m in used),
        two_sided=lit and any(m.two_sided for m in used),
        smooth=bool(geometry.smooth.any()),
        lit=lit,
        gooch=any(m.model == "gooch" for m in used),
    )
    return Prepared(scene, geometry, accel, materials, plan,
                    {"geometry": t1 - t0, "pack": t2 - t1, "embree": t3 - t2,
                     "textures": t4 - t3}, colors=colors)


def material_table(scene: Scene, meshes):
    """(materials, index): the default material, the scene's, then the meshes' file materials;
    ``index`` maps a scene name ("" = default) or a file Material to its position."""
    materials = [Material()] + list(scene.materials.values())
    index = {n: i for i, n in enumerate([""] + list(scene.materials))}
    for mesh in meshes:
        for m in mesh.file_materials:
            if m not in index:
                index[m] = len(materials)
                materials.append(m)
    return tuple(materials), index
