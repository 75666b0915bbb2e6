"""Offscreen rasterizing renderer of the target (moderngl on a headless EGL context).

Phong shading (diffuse + Blinn specular) under a dim sun and the inspector's
LED at the camera, which can be switched on or off. 4x multisampling stands in
for the sensor's pixel-area integration (a real pixel averages the light over
its area; without it a marker's edge would be a hard point-sampled step).

Exposure is taken to track the LED's inverse-square fall-off (auto exposure),
so the LED term carries no 1/r^2: a marker is equally bright at 2.5 m and 12.7 m.

Speed: one context, shader and vertex array for the renderer's life;
framebuffers are kept per size bucket (~1.5x steps, a few cached) and reused; only the
pixel window around the predicted port is rasterized and read back, into a
reused numpy buffer (`render` returns a view of it: copy it if you keep it).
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
out vec4 f_color;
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
    // LED at the camera: light and view directions coincide, h = to_cam
    float nc = max(dot(n, to_cam), 0.0);
    c += led_intensity * (v_kd * nc + ks * pow(nc, shin));
    f_color = vec4(gain * c, 1.0);
}
"""


_BUCKETS_PX = (64, 96, 128, 192, 256, 384, 512, 768, 1024, 1536, 2048, 3072, 4096)
_MAX_CACHED = 12


def _bucket(n: int) -> int:
    for b in _BUCKETS_PX:
        if n <= b:
            return b
    return -(-n // 1024) * 1024


def create_context():
    """A headless moderngl context on EGL. Raises RuntimeError with the reason when none can be made."""
    import moderngl

    try:
        return moderngl.create_standalone_context(backend="egl")
    except Exception as exc:  # noqa: BLE001 - moderngl raises plain Exception subclasses
        raise RuntimeError(
            f"no EGL OpenGL context ({exc}); on Debian install: apt-get install -y libegl1 libgl1 libegl-mesa0 libgl1-mesa-dri"
        ) from exc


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
        ambient: float = 0.02,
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
        self._fbos: dict[tuple[int, int], tuple] = {}
        self._buf = np.empty(intrinsics.width_px * intrinsics.height_px * 3 * 2, np.uint8)

    def _targets(self, w: int, h: int):
        """(draw fbo, resolve fbo or None) for a window of w x h pixels, cached by size bucket.

        Buckets grow by ~1.5x per step (`_BUCKETS_PX`), so a trial's shrinking or growing
        window touches only a few; at most `_MAX_CACHED` are kept (least recently used go).
        """
        key = (_bucket(w), _bucket(h))
        if key in self._fbos:
            self._fbos[key] = self._fbos.pop(key)  # most recently used last
        else:
            while len(self._fbos) >= _MAX_CACHED:
                draw, resolve = self._fbos.pop(next(iter(self._fbos)))
                draw.release()
                if resolve is not None:
                    resolve.release()
            ctx = self.ctx
            depth = ctx.depth_renderbuffer(key, samples=self.samples)
            if self.samples:
                draw = ctx.framebuffer(ctx.renderbuffer(key, 4, samples=self.samples), depth)
                resolve = ctx.framebuffer(ctx.renderbuffer(key, 4))
            else:
                draw, resolve = ctx.framebuffer(ctx.renderbuffer(key, 4), depth), None
            self._fbos[key] = (draw, resolve)
        return self._fbos[key]

    def render(
        self,
        camera_lvlh_m,
        lights_on: bool,
        roi: tuple[int, int, int, int] | None = None,
        slot: int = 0,
        with_coverage: bool = False,
    ):
        """One RGB image of the pixel window `roi` = (col0, row0, width, height) (default: full frame).

        Returns a (height, width, 3) uint8 view into a buffer reused by the next
        call with the same `slot` (0 or 1: e.g. lights on and lights off). With
        `with_coverage`, returns ``(rgb, coverage)``: rgb a fresh (height, width, 3)
        uint8 array and coverage (height, width) float32, the fraction of the
        pixel's samples the target covers (1 on the target, 0 where the clear
        background shows, 0.25 steps at 4x multisampled edges).
        """
        import moderngl

        c0, r0, w, h = (0, 0, self.k.width_px, self.k.height_px) if roi is None else roi
        cam = np.asarray(camera_lvlh_m, float)
        if cam.shape != (3,):
            raise ValueError(f"camera_lvlh_m must have shape (3,), got {cam.shape}")
        draw, resolve = self._targets(w, h)
        proj = gl_projection(self.k, (c0, r0, w, h), self.near_m, self.far_m)
        self.prog["proj"].write(proj.T.astype("f4").tobytes())
        self.prog["cam_pos"].value = tuple(cam)
        self.prog["led_intensity"].value = self.led_intensity if lights_on else 0.0
        draw.use()
        self.ctx.viewport = (0, 0, w, h)
        draw.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)  # alpha 0: the target writes 1, so alpha is its coverage
        self.ctx.enable(moderngl.DEPTH_TEST)
        self.vao.render(moderngl.TRIANGLES)
        src = draw
        if resolve is not None:
            self.ctx.copy_framebuffer(resolve, draw)
            src = resolve
        if with_coverage:
            rgba = np.empty((h, w, 4), np.uint8)
            src.read_into(rgba, viewport=(0, 0, w, h), components=4, alignment=1)
            return np.ascontiguousarray(rgba[..., :3]), rgba[..., 3] * np.float32(1.0 / 255.0)
        n = w * h * 3
        out = self._buf[slot * (self._buf.size // 2) :][:n]
        src.read_into(out, viewport=(0, 0, w, h), components=3, alignment=1)
        return out.reshape(h, w, 3)

    def release(self) -> None:
        for draw, resolve in self._fbos.values():
            draw.release()
            if resolve is not None:
                resolve.release()
        self._fbos.clear()
        self.vao.release()
        self._vbo.release()
        self.prog.release()
