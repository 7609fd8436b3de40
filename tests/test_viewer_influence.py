"""The viewer's influence map with the localised heat frame (issue 21; arap_gle/viewer/
influence.py): a session whose kernel is ``local-wavelets`` on a 10k icosphere shows a
handle's column of the frame's reproducing kernel and a free vertex's one-vertex column,
with no n × n array, headless (openGL3_egl) too."""
from __future__ import annotations

import textwrap
import tracemalloc

import numpy as np
import pytest

from arap_gle.kernels.localized import LocalWaveletKernel
from arap_gle.viewer import Session
from arap_gle.viewer.influence import influence_column

SCENE = textwrap.dedent("""
    description = "10k icosphere, a cap raised with the localised heat frame"
    [mesh]
    generate = "icosphere"
    subdivisions = 5
    [[handle]]
    name = "cap"
    select = { where = "z > 0.98" }
    translate = [0.0, 0.0, 0.2]
    [[handle]]
    name = "south pole"
    select = { nearest = [0.0, 0.0, -1.0] }
    [roi]
    fixed_groups = "handles"
    [method]
    name = "arap-gle"
    iterations = 2
    kernel = { type = "local-wavelets", penalty = ["alpha", 4.0] }
    [view]
    eye = [0.0, -3.0, 1.5]
    target = [0.0, 0.0, 0.5]
    up = "z"
""")


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    p = tmp_path_factory.mktemp("influence") / "cap10k.toml"
    p.write_text(SCENE)
    return Session(p)


def fb_len(K, fr):
    """The longest diffusion length of the frame's levels."""
    return float(K.builder.lengths[int(fr.level.max()) - 1])


def _geo(V, v):
    return np.arccos(np.clip(V @ V[v] / (np.linalg.norm(V, axis=1) * np.linalg.norm(V[v])), -1, 1))


def test_influence_with_the_local_frame(session):
    s = session
    K = s.kernel()
    assert isinstance(K, LocalWaveletKernel) and s.mesh.n == 10242
    H = s.handles()
    V = s.mesh.V
    h = H[0]                                         # a vertex of the cap
    tracemalloc.start()
    w = s.influence(h)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 0.05 * 8.0 * s.mesh.n ** 2, peak   # nothing n × n (840 MB) was made
    # the reproducing kernel of the handles' frame (the one the subspace edit uses) at h
    fr = K.frame(H)
    np.testing.assert_allclose(w, fr.Phi @ (K.weights(fr.level) * fr.Phi[h]), rtol=1e-12,
                               atol=1e-14 * np.abs(w).max())
    assert w[h] > 0 and np.all(np.isfinite(w))
    # local: zero beyond the frame's supports (centres within the cap's radius + ℓ_j of its
    # centre, supports within their radius of a centre; chords, so angles are a bit larger)
    far = _geo(V, int(np.argmax(V[:, 2]))) > 1.05 * (0.2 + fr.radius.max() + fb_len(K, fr))
    assert far.sum() > 0.5 * s.mesh.n and np.all(w[far] == 0.0)
    # a free vertex: its column as a one-vertex handle, a finest-level heat function near it
    v = int(np.argmin(np.abs(V[:, 2])))              # on the equator
    wv = s.influence(v)
    np.testing.assert_allclose(wv, K.columns([v])[:, 0])
    assert wv[v] == wv.max() > 0
    assert np.all(wv[_geo(V, v) > 0.3] == 0.0)
    # the edit's frame was not rebuilt for the free vertex's map
    assert K.frame(H) is fr
    # the same through the module function, and the session's cache follows the handles
    np.testing.assert_allclose(influence_column(K, h, H), w)
    s.set_group_transform("cap", np.eye(4))
    assert s.influence(h) is not w


def test_influence_headless_screenshot(session, tmp_path):
    ps = pytest.importorskip("polyscope")
    from arap_gle.render.frames import RenderError
    from arap_gle.viewer.app import App, open_polyscope

    try:
        open_polyscope(True, 640, 480)
    except (RenderError, RuntimeError) as exc:          # no EGL on this machine
        pytest.skip(f"headless polyscope (openGL3_egl) could not start: {exc}")
    app = App(session, budget=0.02).register()
    try:
        h = int(session.handles()[0])
        w = app.show_influence(h)
        assert app.color_mode == "influence" and app.picked == h
        np.testing.assert_allclose(app.view.quantities["kernel influence"][1], session.influence(h))
        ps.frame_tick()
        out = tmp_path / "influence.png"
        ps.screenshot(str(out), transparent_bg=False)
        from PIL import Image
        img = np.asarray(Image.open(out).convert("RGB"), dtype=np.float64)
        assert img.std() > 5.0                          # not blank
        assert np.all(np.isfinite(w))
    finally:
        app.unregister()
