"""Numerical stability (issue 4): the fast cases of the stress suite.

The scenes and measurements live in raytrace/testing/stress.py (tools/stress.py prints them all
as a table, at larger sizes); these tests assert the same figures at small sizes. Every render
goes through ``stress.img``, which asserts the image is finite, and
``test_no_render_needed_the_nan_guard``
checks that none of them needed the renderer's last NaN/Inf guard to get there.
"""

from __future__ import annotations

import numpy as np
import pytest

from raytrace import config
from raytrace.testing import stress

W, H = 128, 96

SCALES = [(1e-4, 0.0), (1.0, 0.0), (1e4, 0.0), (1.0, 1e5)]


# --- shadow acne ------------------------------------------------------------------------------

@pytest.mark.parametrize("normals", ["auto", "flat"])
@pytest.mark.parametrize("scale,shift", SCALES)
def test_convex_sphere_does_not_shadow_itself(scale, shift, normals):
    changed, covered, _ = stress.acne_convex(scale, shift, W, H, normals)
    assert covered > 2000
    assert changed == 0


@pytest.mark.parametrize("scale,shift", SCALES)
def test_plane_is_lit_outside_the_analytic_shadow_and_dark_inside(scale, shift):
    dark, lit_checked, lit, shadow_checked = stress.acne_plane(scale, shift, W, H)
    assert lit_checked > 3000 and shadow_checked > 200
    assert dark == 0      # acne: lit plane pixels wrongly shadowed
    assert lit == 0       # light leaks: shadowed plane pixels wrongly lit


@pytest.mark.parametrize("scale,shift", SCALES)
def test_tilted_plane_under_grazing_light_has_no_acne(scale, shift):
    changed, covered, _ = stress.shadow_difference(stress.tilted_plane(scale, shift, 80.0, W, H))
    assert covered == W * H
    assert changed == 0


def test_offset_has_a_margin_over_the_smallest_clean_one():
    """The offset in use is 16x the smallest clean one (2**-22), and 2**-24 does show acne, so
    the sweep can tell a too-small offset apart from a clean one."""
    sweep = stress.offset_sweep((22, 24), 96, 72)
    assert sweep[22] == 0
    assert sweep[24] > 0
    assert config.SHADOW_OFFSET_RELATIVE >= 16 * 2.0 ** -22


# --- hit positions ------------------------------------------------------------------------------

def test_barycentric_hit_points_lie_on_the_surface_far_from_the_origin():
    e = stress.hit_position_error(1e5, recentre=True, n=32)
    off_bary, err_bary = e["bary"]
    off_otd, err_otd = e["otd"]
    # float32 round-off of the point itself, |p - c| <= 7 in the centred frame: ulp 4.8e-7
    assert off_bary < 5e-7
    assert off_otd > 2 * off_bary    # o + t·d carries the float32 error of t off the plane
    assert err_bary < 1e-5  # in-plane error: float32 barycentrics, ~1e-6 for a 14-wide triangle


def test_frame_origin_is_stable_and_zero_near_the_world_origin():
    from types import SimpleNamespace as M

    from raytrace.accel import frame_origin

    box = np.array([[-3.0, 0.0, -2.0], [5.0, 1.0, 2.0]])
    assert np.array_equal(frame_origin([M(vertices=box)]), np.zeros(3))
    far = box + 1e5 + 0.3
    c = frame_origin([M(vertices=far)])
    assert np.abs(far - c).max() <= 1.5 * 4.0        # half-size 4 -> grid 4
    small = np.array([[1e5 + 1.0, 1e5 + 0.5, 1e5], [1e5 + 1.1, 1e5 + 0.6, 1e5 + 0.1]])
    assert np.array_equal(frame_origin([M(vertices=far), M(vertices=small)]), c)


def test_recentred_frame_keeps_origin_accuracy_at_1e5():
    """Embree traces in a frame centred on the scene: at 1e5 the errors are those at the origin,
    where the world frame loses them to float32 (ulp(1e5) = 2**-7)."""
    at_origin = stress.hit_position_error(0.0, recentre=True, n=32)
    centred = stress.hit_position_error(1e5, recentre=True, n=32)
    world = stress.hit_position_error(1e5, recentre=False, n=32)
    assert centred["otd"][0] < 2 * at_origin["otd"][0]
    assert centred["bary"][0] < 2 * at_origin["bary"][0]
    assert centred["bary"][1] < 2 * at_origin["bary"][1]
    assert world["bary"][0] > 1000 * centred["bary"][0]      # float32 world positions at 1e5


def test_point_and_spot_lit_scene_renders_the_same_moved_1e5_away():
    biggest, differing = stress.translation_invariance(1e5, 96, 72)
    assert differing == 0
    assert biggest <= 1e-4


# --- shadow terminator --------------------------------------------------------------------------

@pytest.mark.parametrize("subdivisions", [1, 2, 3, 4])
def test_terminator_fix_removes_the_faceted_shadow_edge(subdivisions):
    without, covered, _ = stress.terminator(subdivisions, False, W, H)
    with_fix, _, _ = stress.terminator(subdivisions, True, W, H)
    assert covered > 1500
    assert without > 0        # the artefact exists on a coarse mesh with smooth normals...
    assert with_fix == 0      # ...and Hanika's lift removes it


def test_terminator_fix_holds_far_from_the_frame_centre():
    """A coarse sphere 1e3 from the centre of a large scene: its offsets (2**-18 of 1e3) dwarf
    the lift; pushing the origin to the geometric normal's side would undo the lift there."""
    far = {"shape": "plane", "center": [2000.0, -1.0, 0.0], "normal": [0, 1, 0], "size": 1.0}
    d = stress.sphere_scene(1.0, 0.0, subdivisions=2, plane=False, normals="smooth", width=W,
                            height=H, extra_objects=[far])
    changed, _, _ = stress.shadow_difference(d)
    assert changed == 0


def test_hanika_lift_closed_form():
    """One triangle of a unit sphere's tangent planes, through the renderer's surface stage: the
    lift of its centroid lies above the facet, below the sphere, and a flat triangle's points
    stay where they are."""
    from raytrace.accel import Hits
    from raytrace.surface import PackedGeometry, surface_interaction, triangle_records

    vertices, faces = np.eye(3), np.array([[0, 1, 2]])
    face_normal = np.full((1, 3), 1.0 / np.sqrt(3.0))

    def lifted(corner_normals):
        geo = PackedGeometry(vertices, faces, face_normal, corner_normals.astype(np.float32),
                             np.zeros(1, np.int64), np.array([True]), np.zeros(1, np.int32),
                             triangle_records(vertices, faces, face_normal))
        third = np.full(1, 1.0 / 3, np.float32)
        hits = Hits(np.zeros(1, np.int32), np.zeros(1, np.int32), third, third,
                    np.ones(1, np.float32))
        return surface_interaction(geo, hits, -face_normal, dtype=np.float64).lifted[0]

    p = np.full(3, 1.0 / 3)
    up = lifted(vertices[None])                                     # sphere normals = positions
    assert np.linalg.norm(p) < np.linalg.norm(up) < 1.0
    # closed form: each corner projects p onto its tangent plane x_i = 1, so p' = p + (2/3)·(1/3)
    assert np.allclose(up, p + 2.0 / 9.0, rtol=0, atol=1e-7)         # corner normals are float32
    assert np.allclose(lifted(np.repeat(face_normal[None], 3, axis=1)), p, rtol=0, atol=1e-7)


# --- grazing and degenerate geometry ----------------------------------------------------------

def test_light_in_the_plane_gives_ambient_only():
    assert stress.light_in_plane(64, 48) <= 1e-7


def test_eye_opposite_the_light():
    blinn, phong_err, centre = stress.eye_opposite_light()
    assert blinn == 0.0
    assert phong_err <= 1e-12
    assert centre <= 1e-6


def test_rays_parallel_to_a_plane_see_nothing_of_it():
    changed, brightest = stress.rays_parallel_to_plane(65, 49)
    assert changed == 0
    assert brightest <= stress.GREY * (stress.AMBIENT + 1.0) + 1e-6


def test_zero_area_triangles_change_nothing():
    assert stress.degenerate_triangles(2, 64, 48) == 0.0


def test_needle_triangles_shade_and_shadow_like_a_plane():
    changed, err, covered = stress.needle_plane(1000, width=64, height=48)
    assert covered > 500
    assert changed == 0
    assert err <= 1e-6


def test_unwelded_vertices_shade_like_welded():
    assert stress.duplicated_vertices(2, 64, 48) <= 1e-6


def test_back_to_back_faces_fall_back_to_the_face_normal():
    err, covered = stress.back_to_back(64, 48)
    assert covered > 500
    assert err <= 1e-6


def test_non_manifold_mesh_has_unit_normals_and_bounded_colour():
    unit, over, covered = stress.non_manifold(64, 48)
    assert covered > 300
    assert unit <= 1e-6
    assert over == 0


def test_open_mesh_inside_is_lit():
    changed, covered = stress.open_bowl(2, 64, 48)
    assert covered > 500
    assert changed == 0


def test_published_open_mesh_stays_bounded_and_finite():
    over, guarded, covered = stress.real_open_meshes(("suzanne",), 64, 48)["suzanne"]
    assert covered > 300
    assert over <= 1e-6
    assert guarded == 0


def test_camera_inside_a_closed_mesh():
    err_outside_light, changed_inside_light = stress.camera_inside(64, 48)
    assert err_outside_light <= 1e-7     # all in shadow: no light leaks through the shell
    assert changed_inside_light == 0     # a light inside reaches everything


# --- extreme parameters --------------------------------------------------------------------------

def test_exponents_zero_tiny_and_huge():
    maxima, continuity = stress.exponents(64, 48)
    bound = stress.GREY * (stress.AMBIENT + 1.0) + 1.0 + 1e-6
    assert max(maxima.values()) <= bound
    # p = 0 and p = 1e-3 agree (no 0**0 = 1 highlight where the cosine is <= 0, which would
    # differ by c_p c_l = 1)
    assert continuity["phong"] < stress.CONTINUITY
    assert continuity["blinn-phong"] < stress.CONTINUITY


def test_colours_zero_and_a_million():
    zero, rel, brightest = stress.colour_extremes(64, 48)
    assert zero == 0.0
    assert rel <= 1e-6
    assert brightest > 1e5


def test_one_pixel_and_a_large_image():
    one, mean_abs, rel_mean, _ = stress.image_sizes(256, 32)
    assert one == 0.0
    assert mean_abs <= 0.01
    assert rel_mean <= 0.005


def test_one_and_64_samples():
    err, rel, compared = stress.sample_counts(64, 48, 36)
    assert compared > 300
    assert err <= 1e-6
    assert rel <= 0.01


def test_identical_run_to_run_and_across_threads():
    runs, threads, _ = stress.determinism(64, 48)
    assert (runs, threads) == (0, 0)


def test_no_render_needed_the_nan_guard():
    """Last, so it covers every render above (pytest runs a file's tests in order)."""
    assert stress.nonfinite_warnings() == 0


def test_triangle_records_are_the_rounded_corners_and_their_scale():
    """surface.triangle_records against its definition: each row is float32(v_i - origin) of
    the triangle's three corners, the float32 face normal and max |coordinate| of those rounded
    corners, bit for bit (far origins, negative and tiny coordinates, int32 and int64 faces)."""
    from raytrace.surface import triangle_records

    rng = np.random.default_rng(11)
    cases = (((0.0, 0.0, 0.0), 1.0), ((1e5, -3.3, 7.1), 1e3), ((-2.5, 0.0, 1e-3), 1e-6))
    for origin, spread in cases:
        vertices = np.asarray(origin) + spread * rng.standard_normal((997, 3))
        faces = rng.integers(0, len(vertices), (20000, 3))
        normals = rng.standard_normal((len(faces), 3))
        tri = (vertices[faces].reshape(-1, 9) - np.tile(origin, 3)).astype(np.float32)
        expected = np.concatenate([tri, normals.astype(np.float32),
                                   np.abs(tri).max(axis=1, keepdims=True)], axis=1)
        for f in (faces, faces.astype(np.int32)):
            got = triangle_records(vertices, f, normals, origin)
            assert got.dtype == np.float32 and got.view(np.uint32).tobytes() == \
                expected.view(np.uint32).tobytes()
