"""Offscreen rasterizing renderer of the target (moderngl on a headless EGL context).

Phong shading (diffuse + Blinn specular) under a dim sun and the inspector's
LED at the camera, which can be switched on or off. 4x multisampling stands in
for the sensor's pixel-area integration (a real pixel averages the light over
its area; without it a marker's edge would be a hard point-sampled step).

Exposure is taken to track the LED's inverse-square fall-off (auto exposure),
so the LED term carries no 1/r^2: a marker is equally bright at 2.5 m and 12.7 m.

Speed: one context, shader, vertex array, lighting and projection for the
renderer's life; one full-frame framebuffer; only the pixel window asked for
is cleared, rasterized, resolved and read back; one draw gives both the
lights-on and the lights-off image (two colour attachments: the off image is the
same fragment without the LED term, bit for bit what a separate LED-off draw
gives), and its alpha is the target's coverage. `render_batch` renders many
views with that state.

Why a window is a scissor rectangle of the full frame's draw: every window is
drawn with the full frame's projection and viewport, and the scissor test keeps
the rasterizer to the window's pixels, so a window's pixels are the full
frame's, bit for bit, whatever its size and position (tested): llvmpipe
rasterizes a pixel from the triangle's setup and the pixel's position alone,
and neither changes with the window. A window drawn instead at the
framebuffer's origin through its own sub-frustum (this renderer until
2026-12-20) moves the float viewport transform and attribute planes: over 60
views at 0.3-12 m, 150 of 1.7 million window pixel values differed from the
full frame's, by 1 to 41 levels (a multisample flipping between a marker or the
body and the port plate at an edge), so two windows of one view did not agree
where they overlapped. For the same reason views are not tiles of a shared
atlas (a window moved by one pixel changed edge pixels by 1 to 53 levels). The
scissored draw costs what the sub-frustum draw did (raster-bound, ~250 ns per
window pixel with 4x multisampling, ~0.15 ms per draw).
"""

from __future__ import annotations

import numpy as np

from proxops.scene.target import TargetModel
from proxops.truth.camera.geometry import R_CAM_FROM_LVLH, Intrinsics, gl_projection

_VERTEX = """
#version 330
uniform mat4 proj;
uniform mat3 rot;
uniform vec3 cam_pos;
in vec3 in_pos;
in vec3 in_nrm;
in vec3 in_kd;
in vec2 in_ks;
out vec3 v_pos;
out vec3 v_nrm;
out vec3 v_kd;
out vec2 v_ks;
void main() {
    v_pos = rot * (in_pos - cam_pos);
    v_nrm = rot * in_nrm;
    v_kd = in_kd;
    v_ks = in_ks;
    gl_Position = proj * vec4(v_pos, 1.0);
}
"""

_FRAGMENT = """
#version 330
uniform vec3 sun_dir;      // unit, camera frame, pointing toward the sun
uniform float sun_intensity;
uniform float led_intensity;
uniform float ambient;
uniform float gain;
in vec3 v_pos;
in vec3 v_nrm;
in vec3 v_kd;
in vec2 v_ks;
layout(location = 0) out vec4 f_on;    // the inspector's LED on
layout(location = 1) out vec4 f_off;   // and off: the same fragment, without the LED term
void main() {
    vec3 to_cam = normalize(-v_pos);
    vec3 n = normalize(v_nrm);
    if (dot(n, to_cam) < 0.0) n = -n;   // two-sided (thin discs)
    float ks = v_ks.x;
    float shin = v_ks.y;
    vec3 c = ambient * v_kd;
    float nl = max(dot(n, sun_dir), 0.0);
    if (nl > 0.0) {
        vec3 h = normalize(sun_dir + to_cam);
        c += sun_intensity * (v_kd * nl + ks * pow(max(dot(n, h), 0.0), shin));
    }
    f_off = vec4(gain * c, 1.0);
    // LED at the camera: light and view directions coincide, h = to_cam
    float nc = max(dot(n, to_cam), 0.0);
    c += led_intensity * (v_kd * nc + ks * pow(nc, shin));
    f_on = vec4(gain * c, 1.0);
}
"""


AMBIENT = 0.02
"""The renderer's ambient light (fraction of full scale times the diffuse reflectance)."""


def lights_off_radiance_max(model: TargetModel, sun_intensity: float, ambient: float = AMBIENT, gain: float = 1.0) -> float:
    """An upper bound (1 = full scale) on any channel of the lights-off render: the shader's
    ``gain * (ambient kd + sun (kd (n.l) + ks (n.h)^shininess))`` with both cosines at their largest, 1."""
    worst = max(max(m.diffuse_rgb) * (ambient + sun_intensity) + sun_intensity * m.specular for m in model.materials)
    return float(gain * worst)


def create_context():
    """A headless moderngl context on EGL. Raises RuntimeError with the reason when none can be made."""
    import moderngl

    try:
        return moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # noqa: BLE001 - moderngl raises plain Exception subclasses
        raise RuntimeError(
            f"no EGL OpenGL context ({exc}); on Debian install: apt-get install -y libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri"
        ) from exc


class _Blit:
    """glBlitFramebuffer of a window, for the multisample resolve (moderngl's `copy_framebuffer` resolves
    the whole framebuffer, however small the window). Entry points come from EGL."""

    _READ, _DRAW, _ATTACHMENT0, _COLOUR_BIT, _NEAREST = 0x8CA8, 0x8CA9, 0x8CE0, 0x4000, 0x2600

    def __init__(self, bind, read_buffer, draw_buffer, blit):
        self._bind, self._read_buffer, self._draw_buffer, self._blit = bind, read_buffer, draw_buffer, blit

    @classmethod
    def load(cls):
        """The entry points of the current EGL context, or None where they cannot be had (then the caller
        falls back to `copy_framebuffer`)."""
        import ctypes

        try:
            egl = ctypes.CDLL("libEGL.so.1")
            egl.eglGetProcAddress.restype = ctypes.c_void_p
            egl.eglGetProcAddress.argtypes = [ctypes.c_char_p]
            names = (b"glBindFramebuffer", b"glReadBuffer", b"glDrawBuffer", b"glBlitFramebuffer")
            addrs = [egl.eglGetProcAddress(n) for n in names]
        except (OSError, AttributeError):
            return None
        if not all(addrs):
            return None
        u, i = ctypes.c_uint, ctypes.c_int
        bind = ctypes.CFUNCTYPE(None, u, u)(addrs[0])
        read_buffer = ctypes.CFUNCTYPE(None, u)(addrs[1])
        draw_buffer = ctypes.CFUNCTYPE(None, u)(addrs[2])
        blit = ctypes.CFUNCTYPE(None, i, i, i, i, i, i, i, i, u, u)(addrs[3])
        return cls(bind, read_buffer, draw_buffer, blit)

    def resolve(self, src_glo: int, dst_glo: int, window, attachments: int) -> None:
        """Resolve the window (col0, row0, w, h) of each colour attachment of framebuffer `src_glo` into the same
        pixels of `dst_glo`."""
        c0, r0, w, h = window
        self._bind(self._READ, src_glo)
        self._bind(self._DRAW, dst_glo)
        for a in range(attachments):
            self._read_buffer(self._ATTACHMENT0 + a)
            self._draw_buffer(self._ATTACHMENT0 + a)
            self._blit(c0, r0, c0 + w, r0 + h, c0, r0, c0 + w, r0 + h, self._COLOUR_BIT, self._NEAREST)


class Renderer:
    """Renders the target seen from the inspector's camera.

    Parameters
    ----------
    model : the target description.
    intrinsics : the camera.
    sun_dir_lvlh : (3,) direction toward the sun in LVLH (normalised here).
    sun_intensity, led_intensity, ambient, gain : light levels (linear, 1 = full scale).
    samples : multisampling (0 or 1 = none).
    near_m, far_m : clip planes.
    """

    def __init__(
        self,
        model: TargetModel,
        intrinsics: Intrinsics = Intrinsics(),
        sun_dir_lvlh=(0.3, 0.6, 0.75),
        sun_intensity: float = 0.25,
        led_intensity: float = 0.9,
        ambient: float = AMBIENT,
        gain: float = 1.0,
        samples: int = 4,
        near_m: float = 0.02,
        far_m: float = 100.0,
        ctx=None,
    ):
        self.model = model
        self.k = intrinsics
        self.near_m, self.far_m = near_m, far_m
        self.ctx = create_context() if ctx is None else ctx
        self.ctx.__enter__()  # current while the objects are made (several renderers may share a process); it stays so
        self.samples = 0 if samples <= 1 else min(int(samples), self.ctx.max_samples)
        self.prog = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        pos, nrm, mat = model.triangles()
        kd = np.array([m.diffuse_rgb for m in model.materials], np.float32)[mat]
        ks = np.array([[m.specular, m.shininess] for m in model.materials], np.float32)[mat]
        data = np.concatenate([pos, nrm, kd, ks], axis=1).astype(np.float32)
        self._vbo = self.ctx.buffer(data.tobytes())
        self.vao = self.ctx.vertex_array(self.prog, [(self._vbo, "3f 3f 3f 2f", "in_pos", "in_nrm", "in_kd", "in_ks")])
        sun = np.asarray(sun_dir_lvlh, float)
        self.prog["sun_dir"].value = tuple(R_CAM_FROM_LVLH @ (sun / np.linalg.norm(sun)))
        self.prog["sun_intensity"].value = sun_intensity
        self.prog["ambient"].value = ambient
        self.prog["gain"].value = gain
        self.prog["rot"].write(R_CAM_FROM_LVLH.T.astype("f4").tobytes())  # GLSL is column-major
        self.led_intensity = led_intensity
        self.prog["led_intensity"].value = led_intensity
        self._fbo, self._fbo_bufs = None, []
        proj = gl_projection(intrinsics, (0, 0, intrinsics.width_px, intrinsics.height_px), near_m, far_m)
        self.prog["proj"].write(proj.T.astype("f4").tobytes())  # every window is drawn with the full frame's
        self._blit = _Blit.load()

    def _targets(self):
        """(draw fbo, resolve fbo or None) of the full frame, made on first use.

        Only a window's own pixels are cleared, drawn, resolved and read. Both have two colour
        attachments (0: LED on, 1: LED off).
        """
        if self._fbo is None:
            ctx = self.ctx
            key = (self.k.width_px, self.k.height_px)
            bufs = [ctx.renderbuffer(key, 4, samples=self.samples) for _ in range(2)]
            bufs.append(ctx.depth_renderbuffer(key, samples=self.samples))
            draw = ctx.framebuffer(bufs[:2], bufs[2])
            resolve = None
            if self.samples:
                bufs += [ctx.renderbuffer(key, 4) for _ in range(2)]
                resolve = ctx.framebuffer(bufs[3:])
            self._fbo, self._fbo_bufs = (draw, resolve), bufs
        return self._fbo

    def _release_targets(self) -> None:
        if self._fbo is not None:
            for fbo in self._fbo:
                if fbo is not None:
                    fbo.release()
            for buf in self._fbo_bufs:
                buf.release()
        self._fbo, self._fbo_bufs = None, []

    def render(
        self,
        camera_lvlh_m,
        lights_on: bool,
        roi: tuple[int, int, int, int] | None = None,
        with_coverage: bool = False,
    ):
        """One RGB image of the pixel window `roi` = (col0, row0, width, height) (default: full frame).

        Returns a fresh (height, width, 3) uint8 array. With `with_coverage`, returns ``(rgb, coverage)``:
        coverage (height, width) float32 is the fraction of the pixel's samples the
        target covers (1 on the target, 0 where the clear background shows, 0.25
        steps at 4x multisampled edges). The same pixels as `render_batch`.
        """
        cam = np.asarray(camera_lvlh_m, float)
        if cam.shape != (3,):
            raise ValueError(f"camera_lvlh_m must have shape (3,), got {cam.shape}")
        window = (0, 0, self.k.width_px, self.k.height_px) if roi is None else tuple(int(v) for v in roi)
        _, on, off, coverage = next(self.render_batch(cam[None], np.array([window])))
        rgb = on if lights_on else off
        return (rgb, coverage) if with_coverage else rgb

    def render_batch(self, camera_lvlh_m, roi):
        """Lights-on image, lights-off image and target coverage of every view.

        Parameters
        ----------
        camera_lvlh_m : (n, 3) camera positions, m.
        roi : (n, 4) int pixel windows (col0, row0, width, height), at most the full frame.

        Yields ``(i, on, off, coverage)`` per view, in input order: i the view's row, then
        (h, w, 3) uint8, (h, w, 3) uint8, (h, w) float32 (see `render`), fresh arrays. The views
        share the context, shader, vertex array, lighting and framebuffer; each is one draw (lights
        on and off as two colour attachments) of the full frame, scissored to the window, so its
        pixels are the full frame's, whatever the window and the views before it (module
        docstring; tests check it).
        """
        cams = np.asarray(camera_lvlh_m, float)
        rois = np.asarray(roi, np.int64)
        n = cams.shape[0]
        if cams.shape != (n, 3) or rois.shape != (n, 4):
            raise ValueError(f"need (n, 3) positions and (n, 4) windows, got {cams.shape} and {rois.shape}")
        if n and (rois[:, 2:].min() < 1 or rois[:, 2].max() > self.k.width_px or rois[:, 3].max() > self.k.height_px):
            raise ValueError("every window must be at least 1 px and at most the full frame")
        for i in range(n):
            c0, r0, w, h = (int(v) for v in rois[i])
            self.ctx.__enter__()  # current for this view (another renderer's context may have been made current since)
            on, off = self._render_tile(cams[i], (c0, r0, w, h))
            yield i, np.ascontiguousarray(on[..., :3]), off, on[..., 3] * np.float32(1.0 / 255.0)

    def _render_tile(self, cam, roi):
        """Draw one view's window (the full frame's draw, scissored) and read both images back: (h, w, 4) and
        (h, w, 3) uint8."""
        import moderngl

        ctx = self.ctx
        c0, r0, w, h = roi
        draw, resolve = self._targets()
        self.prog["cam_pos"].value = tuple(cam)
        draw.use()
        ctx.viewport = (0, 0, self.k.width_px, self.k.height_px)
        # only the window is cleared, drawn, resolved and read (the rest of the framebuffer is never looked at);
        # alpha 0: the target writes 1, so alpha is its coverage
        draw.clear(0.0, 0.0, 0.0, 0.0, depth=1.0, viewport=(c0, r0, w, h))
        ctx.scissor = (c0, r0, w, h)
        ctx.enable(moderngl.DEPTH_TEST)
        try:
            self.vao.render(moderngl.TRIANGLES)
        finally:
            ctx.scissor = None
        src = draw
        if resolve is not None:
            if self._blit is None:
                ctx.copy_framebuffer(resolve, draw)  # the whole framebuffer
            else:
                self._blit.resolve(draw.glo, resolve.glo, (c0, r0, w, h), 2)
            src = resolve
        on = np.empty((h, w, 4), np.uint8)
        off = np.empty((h, w, 3), np.uint8)
        src.read_into(on, viewport=(c0, r0, w, h), components=4, attachment=0, alignment=1)
        src.read_into(off, viewport=(c0, r0, w, h), components=3, attachment=1, alignment=1)
        return on, off

    def release(self) -> None:
        self.ctx.__enter__()
        self._release_targets()
        self.vao.release()
        self._vbo.release()
        self.prog.release()
