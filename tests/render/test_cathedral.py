"""The procedural cathedral: deterministic, occluder-rich, and a user's mesh placed in it."""

from __future__ import annotations

import numpy as np
import pytest

from foveated.errors import FoveatedError
from foveated.render.scenes.cathedral import NAVE_HALF_WIDTH_M, build_cathedral, load_mesh, merge


def test_deterministic_and_seeded():
    a, b = build_cathedral(seed=7, bunnies=6), build_cathedral(seed=7, bunnies=6)
    np.testing.assert_array_equal(a.positions, b.positions)
    c = build_cathedral(seed=8, bunnies=6)
    assert not np.array_equal(a.positions, c.positions)


def test_parts_and_bounds():
    m = build_cathedral()
    assert set(m.parts) >= {"floor", "walls", "vault", "columns", "arches", "pews", "bunnies"}
    assert m.positions.shape == m.normals.shape == (3 * m.triangle_count, 3)
    assert np.allclose(np.linalg.norm(m.normals, axis=1), 1.0, atol=1e-5)
    assert np.abs(m.positions[:, 0]).max() <= NAVE_HALF_WIDTH_M + 1e-6
    assert m.interleaved().shape == (3 * m.triangle_count, 7)
    assert build_cathedral(bunnies=0).parts.get("bunnies", 0) == 0


def test_user_mesh_is_scaled_and_placed(tmp_path):
    import trimesh

    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=(2.0, 4.0, 1.0)).export(path)
    m = load_mesh(path, height_m=1.0, position_m=(1.0, 0.0, -5.0))
    lo, hi = m.positions.min(axis=0), m.positions.max(axis=0)
    np.testing.assert_allclose(lo, [0.75, 0.0, -5.125], atol=1e-6)   # 2 x 4 x 1 scaled by 1/4
    np.testing.assert_allclose(hi, [1.25, 1.0, -4.875], atol=1e-6)
    assert m.triangle_count == 12
    assert merge(build_cathedral(bunnies=0), m).parts["user_mesh"] == 12


def test_bad_mesh(tmp_path):
    with pytest.raises(FoveatedError, match="not found"):
        load_mesh(tmp_path / "none.obj")
    (tmp_path / "bad.ply").write_text("this is not a ply file")
    with pytest.raises(FoveatedError, match="cannot read mesh"):
        load_mesh(tmp_path / "bad.ply")


def test_closed_part_is_the_whole_nave_and_merge_keeps_the_prefix(tmp_path):
    import trimesh

    nave = build_cathedral(bunnies=2)
    assert nave.closed_triangles == nave.triangle_count
    path = tmp_path / "box.obj"
    trimesh.creation.box(extents=(1.0, 1.0, 1.0)).export(path)
    user = load_mesh(path)
    assert user.closed_triangles == 0  # a user's mesh is drawn two-sided
    assert merge(nave, user).closed_triangles == nave.triangle_count
    assert merge(user, nave).closed_triangles == 0  # only a leading run of closed meshes can be culled


def test_indexed_vertices_rebuild_the_triangles():
    from foveated.render.deferred import indexed

    rows = build_cathedral(bunnies=3).interleaved()
    vertices, indices = indexed(rows)
    assert indices.dtype == np.uint32 and len(indices) == len(rows)
    assert len(vertices) < len(rows) / 2  # grids share their corners
    np.testing.assert_array_equal(vertices[indices], rows)


@pytest.mark.gl
def test_culling_back_faces_hides_nothing_that_shows(gl_module):
    # The nave's solids are closed and wound counter-clockwise seen from outside, so culling
    # back faces may change only pixels where a back face won a depth tie on an edge or showed
    # through a crack between touching solids (measured: 31 of 2.07M pixels at 1920x1080).
    from foveated.render.ssao import SSAOMethod
    from foveated.vision.display import get_display
    from foveated.vision.layout import FoveationLayout

    size = (256, 144)
    layout = FoveationLayout((128.0, 72.0), 40.0, 10.0, size)
    m = SSAOMethod(size, get_display("acer-cb280hk").resized(*size))
    try:
        culled = m.render(layout, "reference", "low")
        m.renderer.closed_indices = 0  # everything two-sided, as before culling
        two_sided = m.render(layout, "reference", "low")
    finally:
        m.release()
    changed = np.abs(culled - two_sided).max(axis=-1) > 1e-3
    assert changed.mean() < 1e-3, changed.sum()
