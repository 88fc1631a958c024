"""Viewer of node outputs: an interactive pyvista window, an off-screen PNG or a standalone HTML page.

    import viewer
    viewer.show(structure, "Structure", screenshot="structure.png")
    viewer.show({"Structure": s, "Sizing": z, "FEMResult": f}, "bundle", html="structure.html")

``show`` picks a *preset* by record type (see :mod:`viewer.presets`): stress fields on the surface
with a diverging colour map, cross fields with their singularities, quad meshes coloured by
planarity, members as tubes coloured by axial force (the FEM's, of the governing combination, when a
FEMResult is given) with radius by section, the FEM deformed shape (scaled, the scale in the legend)
and the FEM's first buckling mode with its alpha_cr (when the FEMResult has one). A dict of several
records keyed by type name shows them together (a Structure with its Sizing and FEMResult).

VTK crashes the process (segfault, no exception) when no OpenGL can be loaded, so before the first
render a tiny render runs in a subprocess (:func:`gl_probe`); when it fails, :class:`NoDisplayError`
explains what to install. Without a ``DISPLAY`` the EGL render window is selected before pyvista is
imported. This package reads records by their field names only; it imports no engine internals.
"""
from __future__ import annotations

import os
import subprocess
import sys

__all__ = ["RECORD_TYPES", "NoDisplayError", "gl_probe", "has_display", "render", "show"]

#: record types with a preset; a dict value keyed by these names is shown as one scene
RECORD_TYPES = ("Structure", "Sizing", "FEMResult", "StressField", "CrossField", "PolyMesh", "TriMesh",
                "Boundary")

_PROBE: tuple[bool, str] | None = None


class NoDisplayError(RuntimeError):
    """No window can be opened, or no OpenGL can be loaded for off-screen rendering."""


def has_display() -> bool:
    """True where an interactive window can be opened (an X11/Wayland display, or not Linux)."""
    if not sys.platform.startswith("linux"):
        return True
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _select_gl_backend() -> None:
    # must run before VTK creates its first render window (i.e. before importing pyvista is safest)
    if sys.platform.startswith("linux") and not has_display():
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")


_PROBE_CODE = r"""
import pyvista as pv
pl = pv.Plotter(off_screen=True, window_size=(96, 64))
pl.add_mesh(pv.Sphere(), color="red")
img = pl.screenshot(return_img=True)
pl.close()
print("GL-PROBE-OK", img.shape[0], img.shape[1], float(img.std()))
"""

_INSTALL_HINT = ("install an OpenGL for off-screen rendering, e.g. on Debian/Ubuntu "
                 "`apt-get install -y --no-install-recommends libegl1 libegl-mesa0 libgl1-mesa-dri` "
                 "(EGL, selected automatically without DISPLAY), or libosmesa6 with "
                 "VTK_DEFAULT_OPENGL_WINDOW=vtkOSOpenGLRenderWindow")


def gl_probe(refresh: bool = False, timeout: float = 120.0) -> tuple[bool, str]:
    """Render a tiny scene in a subprocess once (cached per process): ``(ok, message)``.

    Set ``NODEGRAPH_SKIP_GL_PROBE=1`` to skip it (only if you know GL works)."""
    global _PROBE
    if os.environ.get("NODEGRAPH_SKIP_GL_PROBE") == "1":
        return True, "probe skipped (NODEGRAPH_SKIP_GL_PROBE=1)"
    if _PROBE is not None and not refresh:
        return _PROBE
    _select_gl_backend()
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE_CODE], check=False, capture_output=True, text=True,
                           timeout=timeout, env=dict(os.environ))
    except subprocess.TimeoutExpired:
        _PROBE = (False, f"the OpenGL render probe did not finish in {timeout:g} s; {_INSTALL_HINT}")
        return _PROBE
    if r.returncode == 0 and "GL-PROBE-OK" in r.stdout:
        _PROBE = (True, r.stdout.strip().splitlines()[-1])
    else:
        if r.returncode < 0:
            import signal

            try:
                how = f"died with signal {signal.Signals(-r.returncode).name}"
            except ValueError:
                how = f"died with signal {-r.returncode}"
        else:
            how = f"exited with code {r.returncode}"
        import re

        lines = [re.sub(r"\x1b\[[0-9;]*m", "", ln).strip() for ln in (r.stderr or "").strip().splitlines()]
        lines = list(dict.fromkeys(ln for ln in lines if ln))  # drop ANSI colours and repeated lines
        tail = " | ".join(lines[-2:])
        detail = f" ({tail})" if tail else ""
        _PROBE = (False, f"no usable OpenGL: a test render {how}{detail}; {_INSTALL_HINT}")
    return _PROBE


def _pyvista():
    _select_gl_backend()
    import pyvista as pv

    return pv


#: records drawn on other records: ``nodegraph view`` passes the nearest upstream ones along
COMPANIONS = {
    "Sizing": ("Structure", "Boundary"),
    "FEMResult": ("Structure", "Sizing", "Boundary"),
    "Structure": ("Boundary",),
}


def render(value, type_name: str | None = None, *, title: str | None = None, off_screen: bool = True,
           window_size=(1600, 1000), deformed_scale: float | None = None, buckling_scale: float | None = None,
           buckling: str = "auto"):
    """Build and return a ``pyvista.Plotter`` showing ``value`` with the preset of ``type_name``.

    Does not run the GL probe: call :func:`gl_probe` first (``show`` does)."""
    from . import presets

    pv = _pyvista()
    bundle = presets.as_bundle(value, type_name)
    ncols, draw = presets.plan(bundle, deformed_scale=deformed_scale, buckling_scale=buckling_scale,
                               buckling=buckling)
    pl = pv.Plotter(off_screen=off_screen, window_size=tuple(window_size), shape=(1, ncols), border=False)
    draw(pl, pv)
    if title:
        pl.subplot(0, 0)
        pl.add_text(title, position="upper_left", font_size=12, color="black")
    return pl


def show(value, type_name: str | None = None, *, title: str | None = None, screenshot: str | None = None,
         html: str | None = None, window_size=(1600, 1000), deformed_scale: float | None = None,
         buckling_scale: float | None = None, buckling: str | None = None) -> list[str]:
    """Show a record (or a dict of records keyed by type name) and return the paths written.

    screenshot: write an off-screen PNG; html: write a standalone vtk.js page (needs trame-pyvista).
    With neither, an interactive window opens if a display exists, else :class:`NoDisplayError`.
    deformed_scale: magnification of FEM displacements (default: max displacement = 5 % of the span).
    buckling_scale: amplitude of the FEM's first buckling mode as a fraction of the span (default 0.05).
    buckling: "auto" (default: a buckling-mode subplot when the FEMResult has a mode), "only", "off";
    the environment variable ``NODEGRAPH_VIEW_BUCKLING`` sets the default (so that ``nodegraph view``
    can be asked for it).
    """
    if buckling is None:
        buckling = os.environ.get("NODEGRAPH_VIEW_BUCKLING", "auto")
    interactive = screenshot is None and html is None
    if interactive and not has_display():
        raise NoDisplayError("no display to open a window on (DISPLAY is not set); "
                             "write an image with --screenshot FILE.png or a web page with --html FILE.html")
    ok, msg = gl_probe()
    if not ok:
        raise NoDisplayError(msg)
    pl = render(value, type_name, title=title, off_screen=not interactive, window_size=window_size,
                deformed_scale=deformed_scale, buckling_scale=buckling_scale, buckling=buckling)
    written: list[str] = []
    try:
        if screenshot is not None:
            pl.screenshot(str(screenshot))
            written.append(str(screenshot))
        if html is not None:
            _export_html(pl, str(html))
            written.append(str(html))
        if interactive:
            pl.show(title=title or "nodegraph viewer")
    finally:
        pl.close()
    return written


def _export_html(pl, path: str) -> None:
    try:
        comp = pl.trame  # pyvista >= 0.49 (trame-pyvista); missing component -> AttributeError/ImportError
    except (AttributeError, ImportError):
        comp = None
    try:
        if comp is not None and hasattr(comp, "export_html"):
            comp.export_html(path)
        else:
            pl.export_html(path)
    except ImportError as e:
        raise NoDisplayError(f"HTML export needs trame: pip install trame-pyvista nest_asyncio2 ({e})") from None
