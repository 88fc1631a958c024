"""Viewer: presets render non-blank PNGs off-screen, HTML export, the GL crash probe, geometry helpers."""
from __future__ import annotations

import os
import shutil
import subprocess

import numpy as np
import pytest

import viewer
from viewer import presets, samples


@pytest.fixture(scope="module")
def gl():
    ok, msg = viewer.gl_probe()
    if not ok:
        pytest.skip(f"no OpenGL for off-screen rendering: {msg}")
    return msg


@pytest.fixture(scope="module")
def dome():
    s = samples.sample_structure(7)
    return {"Structure": s, "Sizing": samples.sample_sizing(s), "FEMResult": samples.sample_fem(s)}


def _image(path):
    from PIL import Image

    return np.asarray(Image.open(path).convert("RGB")).astype(int)


def _assert_not_blank(img, min_fraction=0.03):
    bg = np.array([255, 255, 255])  # presets.BACKGROUND
    differs = np.abs(img - bg).sum(axis=2) > 30
    assert differs.mean() > min_fraction, f"only {differs.mean():.4f} of the pixels differ from the background"
    assert img.std() > 10
    colours = np.unique(img.reshape(-1, 3) // 8, axis=0)
    assert len(colours) > 50, f"only {len(colours)} distinct colours"


def test_structure_screenshot_shows_tension_and_compression(gl, dome, tmp_path):
    png = tmp_path / "structure.png"
    written = viewer.show({"Structure": dome["Structure"], "Sizing": dome["Sizing"]}, "bundle",
                          screenshot=str(png), window_size=(800, 500))
    assert written == [str(png)]
    img = _image(png)
    assert img.shape == (500, 800, 3)
    _assert_not_blank(img)
    # coolwarm: tension members red, compression blue, both present in the sample (forces of both signs)
    red = (img[..., 0] - img[..., 2] > 80).sum()
    blue = (img[..., 2] - img[..., 0] > 80).sum()
    assert red > 50 and blue > 50, (red, blue)


def test_fem_bundle_draws_both_subplots(gl, dome, tmp_path):
    png = tmp_path / "fem.png"
    viewer.show(dome, "bundle", screenshot=str(png), window_size=(1000, 500), deformed_scale=50.0)
    img = _image(png)
    left, right = img[:, :500], img[:, 500:]
    _assert_not_blank(left)
    _assert_not_blank(right)
    # viridis yellow-green on the deformed side only (displacement colour map)
    def greenish(a):
        return ((a[..., 1] > 150) & (a[..., 2] < 120) & (a[..., 0] < 230)).sum()

    assert greenish(right) > 30 and greenish(right) > 3 * greenish(left)


@pytest.mark.parametrize("kind", ["StressField", "CrossField", "PolyMesh", "Boundary", "Structure"])
def test_each_preset_renders(gl, tmp_path, kind, dome):
    value = {"StressField": samples.sample_stress_field(10), "CrossField": samples.sample_cross_field(8),
             "PolyMesh": samples.sample_poly_mesh(6), "Boundary": samples.sample_boundary(),
             "Structure": dome["Structure"]}[kind]
    png = tmp_path / f"{kind}.png"
    viewer.show(value, kind, screenshot=str(png), window_size=(600, 400), title=kind)
    _assert_not_blank(_image(png), min_fraction=0.005 if kind == "Boundary" else 0.03)


def test_html_export(gl, dome, tmp_path):
    pytest.importorskip("trame_vtk")
    html = tmp_path / "scene.html"
    viewer.show(dome, "bundle", html=str(html), window_size=(800, 500))
    text = html.read_text(encoding="utf-8", errors="replace")
    assert len(text) > 100_000 and "vtk" in text.lower()
    assert "<script src=\"http" not in text  # standalone: scene and vtk.js embedded


@pytest.mark.skipif(shutil.which("chromium") is None, reason="chromium not installed (see docs/viewer.md)")
def test_html_renders_in_headless_chromium(gl, dome, tmp_path):
    html = tmp_path / "scene.html"
    viewer.show({"Structure": dome["Structure"], "Sizing": dome["Sizing"]}, "bundle", html=str(html))
    shot = tmp_path / "chromium.png"
    subprocess.run(["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                    "--window-size=1000,700", "--virtual-time-budget=15000", f"--screenshot={shot}",
                    html.resolve().as_uri()], check=True, capture_output=True, timeout=120)
    img = _image(shot)
    # the vtk.js page has its own (non-white) background; require many colours and a structure
    assert img.std() > 5 and len(np.unique(img.reshape(-1, 3) // 8, axis=0)) > 20


def test_interactive_without_display_is_a_clear_error(monkeypatch, dome):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not viewer.has_display():
        with pytest.raises(viewer.NoDisplayError, match="--screenshot"):
            viewer.show(dome["Structure"], "Structure")
    else:  # pragma: no cover - not Linux
        pytest.skip("platform always has a display")


def test_crashing_gl_probe_gives_no_display_error(monkeypatch, tmp_path, dome):
    # a render that dies like VTK without GL (SIGSEGV) must become an exception, not kill the caller
    monkeypatch.setattr(viewer, "_PROBE_CODE", "import os, signal; os.kill(os.getpid(), signal.SIGSEGV)")
    monkeypatch.setattr(viewer, "_PROBE", None)
    monkeypatch.delenv("NODEGRAPH_SKIP_GL_PROBE", raising=False)
    ok, msg = viewer.gl_probe()
    assert not ok and "SIGSEGV" in msg and "libegl" in msg
    with pytest.raises(viewer.NoDisplayError, match="OpenGL"):
        viewer.show(dome["Structure"], "Structure", screenshot=str(tmp_path / "x.png"))
    assert not (tmp_path / "x.png").exists()


def test_real_gl_crash_is_caught(monkeypatch):
    # VTK's OSMesa window without libOSMesa installed segfaults in the render: the probe must report it
    import ctypes.util

    if ctypes.util.find_library("OSMesa"):
        pytest.skip("libOSMesa is installed here: the OSMesa window would work")
    monkeypatch.setenv("VTK_DEFAULT_OPENGL_WINDOW", "vtkOSOpenGLRenderWindow")
    monkeypatch.setattr(viewer, "_PROBE", None)
    monkeypatch.delenv("NODEGRAPH_SKIP_GL_PROBE", raising=False)
    ok, msg = viewer.gl_probe()
    assert not ok and "OpenGL" in msg and "\x1b[" not in msg


def test_sizing_alone_is_refused_with_a_hint(dome):
    with pytest.raises(ValueError, match="Structure"):
        presets.plan(presets.as_bundle(dome["Sizing"], "Sizing"))
    with pytest.raises(ValueError, match="no viewer preset"):
        presets.as_bundle({"foo": np.zeros(3)}, "Foo")
    assert presets.guess_type(dome["Structure"]) == "Structure"


def test_tube_arrays_geometry():
    rng = np.random.default_rng(3)
    P0, P1 = rng.normal(size=(20, 3)), rng.normal(size=(20, 3))
    r = rng.uniform(0.01, 0.1, 20)
    n = 10
    pts, faces = presets.tube_arrays(P0, P1, r, n_sides=n)
    assert pts.shape == (20 * 2 * n, 3) and len(faces) == 20 * n * 5
    pts = pts.reshape(20, 2, n, 3)
    a = (P1 - P0) / np.linalg.norm(P1 - P0, axis=1)[:, None]
    for end, P in ((0, P0), (1, P1)):
        d = pts[:, end] - P[:, None, :]
        assert np.allclose(np.linalg.norm(d, axis=2), r[:, None])  # on the circle of radius r
        assert np.allclose(np.einsum("mkj,mj->mk", d, a), 0, atol=1e-12)  # in the plane normal to the axis


def test_polygon_faces_mixed_and_scales():
    fv = np.array([0, 1, 2, 3, 3, 2, 4])
    fo = np.array([0, 4, 7])
    assert presets.polygon_faces(fv, fo).tolist() == [4, 0, 1, 2, 3, 3, 3, 2, 4]
    assert presets.nice_scale(37.0) == 20.0 and presets.nice_scale(0.07) == pytest.approx(0.05)
    assert presets.nice_scale_up(4.7) == 5.0 and presets.nice_scale_up(5.2) == 10.0 and presets.nice_scale_up(2) == 2
    V = np.array([[0, 0, 0], [10.0, 0, 0]])
    u = np.array([[0, 0, 0], [0, 0, -0.01]])
    k = presets.auto_deformed_scale(V, u)
    assert k == 50.0  # 5 % of the 10 m span = 0.5 m = 50 x 10 mm


def test_viewer_does_not_import_engine_internals():
    import ast
    import pathlib

    for f in pathlib.Path(viewer.__file__).parent.glob("*.py"):
        tree = ast.parse(f.read_text())
        mods = {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
        mods |= {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
        assert not any(m.split(".")[0] in ("nodegraph", "nodes") for m in mods), (f.name, mods)


def test_probe_uses_egl_without_display(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.delenv("VTK_DEFAULT_OPENGL_WINDOW", raising=False)
    viewer._select_gl_backend()
    if viewer.sys.platform.startswith("linux"):
        assert os.environ["VTK_DEFAULT_OPENGL_WINDOW"] == "vtkEGLRenderWindow"


# ------------------------------------------------------------------------------------------------
# FEM colours and the buckling mode (FEMResult with load-combination and buckling fields)
def _purple(a):  # plasma's low and middle range (blue-violet to magenta): the buckling-mode colour map
    return ((a[..., 0] > 90) & (a[..., 2] > 110) & (a[..., 1] < 90)).sum()


def test_buckling_mode_is_a_third_subplot_in_the_screenshot(gl, tmp_path):
    s = samples.sample_structure(7)
    bundle = {"Structure": s, "Sizing": samples.sample_sizing(s), "FEMResult": samples.sample_fem(s, stability=True)}
    png = tmp_path / "buckling.png"
    viewer.show(bundle, "bundle", screenshot=str(png), window_size=(1200, 400), deformed_scale=50.0)
    img = _image(png)
    cols = [img[:, :400], img[:, 400:800], img[:, 800:]]
    for c in cols:
        _assert_not_blank(c)
    assert _purple(cols[2]) > 200 and _purple(cols[2]) > 5 * max(_purple(cols[0]), _purple(cols[1]), 1)
    # the headless path of `nodegraph view` (no buckling argument): the environment chooses the mode alone
    png2 = tmp_path / "only.png"
    os.environ["NODEGRAPH_VIEW_BUCKLING"] = "only"
    try:
        viewer.show(bundle, "bundle", screenshot=str(png2), window_size=(600, 400))
    finally:
        del os.environ["NODEGRAPH_VIEW_BUCKLING"]
    only = _image(png2)
    _assert_not_blank(only)
    assert _purple(only) > 200


def test_buckling_plan_columns_and_amplitude():
    s = samples.sample_structure(5)
    f = samples.sample_fem(s, stability=True)
    assert presets.plan({"Structure": s, "FEMResult": f})[0] == 3
    assert presets.plan({"Structure": s, "FEMResult": f}, buckling="off")[0] == 2
    assert presets.plan({"Structure": s, "FEMResult": f}, buckling="only")[0] == 1
    assert presets.plan({"Structure": s, "FEMResult": samples.sample_fem(s)})[0] == 2
    with pytest.raises(ValueError, match="buckling_mode"):
        presets.plan({"Structure": s, "FEMResult": samples.sample_fem(s)}, buckling="only")
    with pytest.raises(ValueError, match="buckling_mode"):
        presets.plan({"Structure": s, "FEMResult": dict(f, buckling_mode=f["buckling_mode"][:-1])})
    phi = presets.unit_mode(3.0 * f["buckling_mode"])
    assert np.linalg.norm(phi, axis=1).max() == pytest.approx(1.0)
    assert presets.plan_span(np.array([[0, 0, 5.0], [3.0, 4.0, 0]])) == pytest.approx(5.0)


def test_member_colours_follow_the_fem_force(gl, tmp_path):
    s = samples.sample_structure(7)
    s["axial_force"] = -np.abs(s["axial_force"]) - 1e3          # Planarize: every member in compression (blue)
    z = samples.sample_sizing(s)
    f = samples.sample_fem(s, stability=True)
    f["axial_force_governing"] = np.abs(s["axial_force"])        # the FEM's governing combination: all in tension
    assert presets.member_force({"Structure": s, "FEMResult": f})[1] == "FEM, governing combination"
    g = {k: v for k, v in f.items() if k != "axial_force_governing"}
    assert np.array_equal(presets.member_force({"Structure": s, "FEMResult": g})[0], f["axial_force"])
    assert np.array_equal(presets.member_force({"Structure": s})[0], s["axial_force"])
    png = tmp_path / "fem_colours.png"
    viewer.show({"Structure": s, "Sizing": z, "FEMResult": f}, "bundle", screenshot=str(png), window_size=(1200, 400),
                buckling="off")
    left = _image(png)[:340, :600]  # above the colour bar (which has both colours)
    red = (left[..., 0] - left[..., 2] > 80).sum()
    blue = (left[..., 2] - left[..., 0] > 80).sum()
    assert red > 200 and red > 10 * max(blue, 1), (red, blue)
