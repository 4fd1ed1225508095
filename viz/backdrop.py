"""The still part of the scene drawn once and copied into each frame: the gradient background, the shaded shell
and the grid lines of the sphere of reach (or the floor grid), the colour bar, the title and the corner's axes.

On a software renderer (Mesa llvmpipe, a machine without a GPU) a frame's cost is mostly pixels filled: at
1024×768 the gradient background alone took ~4 ms a frame and the shell (a lit sphere filling a third of the
window) ~3.5 ms, of ~17 ms. Neither changes while the camera and the window stay as they are, which is every frame
of a live view with a fixed camera. So they are drawn by a renderer of their own in layer 0 (sharing the view's
camera and lights), their pixels kept in a framebuffer of ours, and on the frames after that copied into the
window's framebuffer (``glBlitFramebuffer`` without scaling: a memory copy in llvmpipe, ~0.5 ms) before the view's
renderer (layer 1, which keeps the colour it finds and clears only depth) draws the rest. A change of the camera,
of the window's size or of what the backdrop holds draws it again.

Nothing drawn by the view's renderer needs the backdrop's depth: the shell is the far half of the sphere of reach
(its front faces culled), behind everything inside the sphere, and the gradient is the background. The grid lines
on the sphere's near half (and a floor seen from below) are drawn behind the trails and frames they would cross,
which stay whole; the colour bar and the title sit at the window's edges. The lines cost ~1.6 ms of CPU a frame
and the bar ~1.1 (the one-sensor live window at 1024×768, toggled in turn), every frame, for the same pixels.
"""
from __future__ import annotations

GL_COLOR_BUFFER_BIT = 0x4000
GL_NEAREST = 0x2600
GL_READ_FRAMEBUFFER = 0x8CA8
GL_DRAW_FRAMEBUFFER = 0x8CA9
GL_SCISSOR_TEST = 0x0C11
VTK_UNSIGNED_CHAR = 3


class Backdrop:
    """A layer-0 renderer for the still props, drawn again only when its picture would change (module docstring).

    ``plotter``: the view's ``pyvista.Plotter`` (its renderer becomes layer 1). Add props with :meth:`add`, set
    the gradient with :meth:`set_gradient`. ``cache``: False draws the backdrop every frame (the plain layered
    scene; the same picture)."""

    def __init__(self, plotter, cache: bool = True) -> None:
        import vtk

        self.plotter = plotter
        main = plotter.renderer
        rw = plotter.render_window
        self.renderer = vtk.vtkRenderer()
        self.renderer.SetLayer(0)
        self.renderer.SetViewport(main.GetViewport())
        self.renderer.SetActiveCamera(main.GetActiveCamera())
        self.renderer.SetInteractive(False)
        self.renderer.AutomaticLightCreationOff()
        lights = main.GetLights()
        lights.InitTraversal()
        for _ in range(lights.GetNumberOfItems()):
            self.renderer.AddLight(lights.GetNextItem())
        if rw.GetNumberOfLayers() < 2:
            rw.SetNumberOfLayers(2)
        for_layers = rw.GetRenderers()
        for_layers.InitTraversal()
        others = [for_layers.GetNextItem() for _ in range(for_layers.GetNumberOfItems())]
        for r in others:                       # every renderer already there draws over the backdrop
            r.SetLayer(max(1, r.GetLayer()))
        rw.AddRenderer(self.renderer)
        self.cache = cache
        self.redraws = 0                        # how many frames drew the backdrop (the others copied it)
        self._fbo = None
        self._key = None
        self._corners: list = []                # the renderers of orientation markers drawn into the backdrop
        self.named: dict[str, object] = {}      # the props moved in, by their names among the plotter's actors
        self._restore = False
        self._capture = False
        rw.AddObserver("StartEvent", self._before_frame)
        main.AddObserver("StartEvent", self._before_view)
        rw.AddObserver("EndEvent", self._after_frame)

    def add(self, prop, name: str | None = None) -> None:
        """Move ``prop`` (a 3D prop drawn behind whatever the view draws, or a 2D one at the window's edge) into the
        backdrop; ``name``: its name among the plotter's actors (which it leaves), kept in :attr:`named`. A change
        of the prop itself (its position, text, visibility) draws the backdrop again; a change of what it shows
        that does not touch the prop (a colour map) needs :meth:`invalidate`."""
        self.plotter.renderer.RemoveViewProp(prop)
        self.renderer.AddViewProp(prop)
        if name is not None:
            self.named[name] = prop
        self._key = None

    def add_marker(self, widget) -> None:
        """Draw ``widget`` (a ``vtkOrientationMarkerWidget``: a renderer of its own in a corner viewport, turned
        with the camera) into the backdrop: it follows the backdrop's renderer (the view's camera; its start
        comes before the marker's renderer draws, so the marker is never a frame behind) and draws in layer 0 over
        the gradient, kept and copied with the rest while the camera stays (~0.8 ms of CPU a frame otherwise)."""
        widget.SetEnabled(0)
        widget.SetCurrentRenderer(self.renderer)
        widget.SetEnabled(1)                   # (its renderer joins the window again, after the backdrop's)
        corner = widget.GetRenderer()
        corner.SetLayer(0)
        corner.SetPreserveColorBuffer(1)       # over the gradient, not a box of its own background colour
        self._corners.append(corner)
        self._key = None

    def set_gradient(self, bottom, top) -> None:
        """The background: ``bottom`` to ``top`` (RGB 0-1), or one colour when ``top`` is None."""
        self.renderer.SetBackground(*bottom)
        if top is None:
            self.renderer.GradientBackgroundOff()
        else:
            self.renderer.SetBackground2(*top)
            self.renderer.GradientBackgroundOn()
        self._key = None

    def invalidate(self) -> None:
        """Draw the backdrop again at the next frame (a prop of it changed)."""
        self._key = None

    def _picture_key(self) -> tuple:
        cam = self.renderer.GetActiveCamera()
        props = self.renderer.GetViewProps()
        props.InitTraversal()
        held = tuple((p.GetVisibility(), p.GetMTime()) for p in (props.GetNextProp()
                                                                  for _ in range(props.GetNumberOfItems())))
        return (tuple(self.plotter.render_window.GetSize()), cam.GetPosition(), cam.GetFocalPoint(),
                cam.GetViewUp(), cam.GetViewAngle(), cam.GetParallelProjection(), cam.GetParallelScale(),
                cam.GetClippingRange(), self.renderer.GetViewport(), held,
                tuple(c.GetViewport() for c in self._corners))

    def _before_frame(self, *_) -> None:
        """The window is about to render: copy the kept backdrop if its picture is the same, else draw it."""
        key = self._picture_key() if self.cache else None
        self._restore = key is not None and key == self._key and self._fbo is not None
        self._capture = self.cache and not self._restore
        for r in (self.renderer, *self._corners):
            r.SetDraw(not self._restore)
        if not self._restore:
            self.redraws += 1
            self._key = key

    def _after_frame(self, *_) -> None:
        """A frame that drew the backdrop is done: key the kept picture by its props as they are now (a text or a
        colour bar marks itself modified while it draws the first time)."""
        if self._capture and self._key is not None:
            self._key = self._picture_key()

    def _before_view(self, *_) -> None:
        """The view's renderer starts (the backdrop's is done): keep what the backdrop drew, or put it back."""
        if not (self._restore or self._capture):
            return
        rw = self.plotter.render_window
        w, h = rw.GetSize()
        target = rw.GetRenderFramebuffer()
        if target is None:
            return
        if self._capture and not self._ensure_fbo(rw, w, h):
            self._key = None
            return
        state = rw.GetState()
        state.vtkglDisable(GL_SCISSOR_TEST)       # a blit is clipped by the scissor box
        extent = (0, w, 0, h)
        if self._capture:
            target.Bind(GL_READ_FRAMEBUFFER)
            target.ActivateReadBuffer(0)
            self._fbo.Bind(GL_DRAW_FRAMEBUFFER)
            self._fbo.ActivateDrawBuffer(0)
        else:
            self._fbo.Bind(GL_READ_FRAMEBUFFER)
            self._fbo.ActivateReadBuffer(0)
            target.Bind(GL_DRAW_FRAMEBUFFER)
        self._fbo.Blit(extent, extent, GL_COLOR_BUFFER_BIT, GL_NEAREST)
        target.Bind()                              # read and draw: the window's framebuffer again
        target.ActivateReadBuffer(0)
        target.ActivateDrawBuffer(0)

    def _ensure_fbo(self, rw, w: int, h: int) -> bool:
        from vtkmodules.vtkRenderingOpenGL2 import vtkOpenGLFramebufferObject

        if self._fbo is not None and tuple(self._fbo.GetLastSize()) == (w, h):
            return True
        if self._fbo is None:
            self._fbo = vtkOpenGLFramebufferObject()
            self._fbo.SetContext(rw)
            state = rw.GetState()
            state.PushFramebufferBindings()
            ok = self._fbo.PopulateFramebuffer(w, h, True, 1, VTK_UNSIGNED_CHAR, False, 0, 0)
            state.PopFramebufferBindings()
            if not ok:
                self._fbo = None
                self.cache = False
                return False
            return True
        state = rw.GetState()
        state.PushFramebufferBindings()
        self._fbo.Resize(w, h)
        state.PopFramebufferBindings()
        return True

    def release(self) -> None:
        """Free the kept picture (before the window closes)."""
        if self._fbo is not None:
            self._fbo.ReleaseGraphicsResources(self.plotter.render_window)
            self._fbo = None
