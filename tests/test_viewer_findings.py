"""The viewer draws a mesh's findings on request (issue 18 step 5): what is drawn (plain
arrays), and the polyscope structures driven headless (openGL3_egl): registered with
``show_findings=True``, following the edit, toggled, removed."""
from __future__ import annotations

import numpy as np
import pytest

from arap_gle import Mesh
from arap_gle.viewer.findings import finding_geometry
from test_mesh_defects import CORPUS, F0, V0, n0
from test_mesh_files import _off


def _messy():
    """The sphere with a fin on edge (a, b) of face 0 (an edge in three faces), a duplicated
    face and a vertex in no face."""
    a, b, c = F0[0]
    V = np.vstack([V0, 1.3 * 0.5 * (V0[a] + V0[b]), [[5.0, 5, 5]]])
    F = np.vstack([F0, [[a, b, n0]], F0[5:6]])
    return V, F


def test_finding_geometry():
    V, F = _messy()
    m = Mesh(V, F, name="messy")
    geo = {kind: (shape, v, e) for kind, shape, v, e in finding_geometry(m.diagnosis, m.F)}
    assert set(geo) == {f.kind for f in m.diagnosis.findings}
    assert geo["unreferenced-vertex"][0] == "points" and geo["unreferenced-vertex"][1].tolist() == [n0 + 1]
    shape, nodes, edges = geo["non-manifold-edge"]
    drawn = {tuple(sorted(nodes[e].tolist())) for e in edges}
    assert shape == "curves" and {tuple(sorted(F0[0][:2].tolist()))} <= drawn
    assert drawn == {tuple(e) for e in m.diagnosis.ids("non-manifold-edge").tolist()}
    shape, corners, _ = geo["duplicate-face"]
    assert shape == "points" and corners.tolist() == [F[-1].tolist()]
    # every id, not only the first 8 the finding's message shows
    V, F, *_ = CORPUS["bowtie"]
    d = Mesh(V, F).diagnosis
    geo = {k: v for k, _, v, _ in finding_geometry(d, F)}
    assert geo["non-manifold-vertex"].tolist() == d.ids("non-manifold-vertex").tolist()


ps = pytest.importorskip("polyscope")


@pytest.fixture(scope="module")
def polyscope():
    from arap_gle.viewer.app import open_polyscope
    from arap_gle.render import RenderError

    try:
        return open_polyscope(True, 640, 480)
    except (RenderError, RuntimeError) as exc:  # no EGL on this machine
        pytest.skip(f"headless polyscope (openGL3_egl) could not start: {exc}")


def test_app_draws_toggles_and_removes_the_findings(tmp_path, polyscope):
    from arap_gle.scene.loader import load_scene
    from arap_gle.viewer import Session
    from arap_gle.viewer.app import App

    V, F = _messy()
    (tmp_path / "messy.off").write_text(_off(V, F.tolist()))
    south, north = int(V0[:, 2].argmin()), int(V0[:, 2].argmax())
    scene = tmp_path / "messy.toml"
    scene.write_text(f'[mesh]\npath = "messy.off"\n\n[[handle]]\nname = "top"\nselect = {{ ids = [{north}] }}\n'
                     f'translate = [0, 0, 0.3]\n\n[[handle]]\nname = "bottom"\nselect = {{ ids = [{south}] }}\n\n'
                     '[method]\nname = "naive-laplacian"\n')
    s = Session(load_scene(scene))
    app = App(s, budget=0.05, show_findings=True).register()
    try:
        kinds = [f.kind for f in s.mesh.diagnosis.findings]
        assert {"non-manifold-edge", "duplicate-face", "unreferenced-vertex"} <= set(kinds)
        names = app.findings_view.names
        assert names == [f"findings: {k}" for k in kinds]
        edge = ps.get_curve_network("findings: non-manifold-edge")
        stray = ps.get_point_cloud("findings: unreferenced-vertex")
        assert edge.is_enabled() and stray.is_enabled()
        for _ in range(20):            # the edit moves the surface; the findings follow it
            ps.frame_tick()
            if s.done:
                break
        assert s.done and np.abs(s.U - s.mesh.V).max() > 0.1
        nodes = np.unique(s.mesh.diagnosis.ids("non-manifold-edge"))
        pos = ps.get_curve_network("findings: non-manifold-edge").get_buffer("nodePositions")
        drawn = np.array([pos.get_value(k).as_tuple() for k in range(nodes.size)])
        np.testing.assert_allclose(drawn, s.U[nodes], atol=1e-5)
        app.show_findings(False)
        assert not edge.is_enabled() and not stray.is_enabled()
        app.show_findings(True)
        assert edge.is_enabled()
    finally:
        app.unregister()
    for name in names:
        assert not ps.has_point_cloud(name) and not ps.has_curve_network(name)
    # off by default
    app = App(s).register()
    try:
        assert app.findings_view is None and not ps.has_point_cloud("findings: unreferenced-vertex")
    finally:
        app.unregister()
