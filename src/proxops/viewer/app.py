"""The viser web viewer: serves the scene tree of one trial, with its panels, plots and timeline.

Every pose sent to the browser is read from the `SceneTree` (`proxops.scene.tree`),
which `drive_rpo` sets from the trial's truth and estimate at the shown step; the
viser scene mirrors the tree's hierarchy (one viser frame per tree node, same path,
same parent-relative pose). Geometry hangs under those frames.
"""

from __future__ import annotations

import contextlib
import html
import json
import math
import os
import socket
import sys
import threading
import time
from pathlib import Path

import numpy as np

from proxops.scene.tree import IN_M, SceneTree, drive_rpo, rpo_scene
from proxops.viewer.track import TrialTrack

CM = 100.0  # panels and plots show the paper's centimetres
_PLOT_POINTS = 400
CAMERAS = ("overview", "port", "follow")
"""Camera presets: the whole approach, a close-up of the docking port, the inspector and the port together."""
_LINE_POINTS = 1500


def check_port(host: str, port: int) -> None:
    """Raise OSError (with a plain message) unless `host` is an address of this machine and `port` is free on it."""
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except socket.gaierror as e:
        raise OSError(f"{host!r} is not a valid host address ({e.strerror})") from None
    family, _, _, _, addr = infos[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        try:
            s.bind(addr)
        except OSError as e:
            raise OSError(f"cannot listen on {host}:{port}: {e.strerror}") from None


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port that is free on `host` (IPv4 or IPv6) right now."""
    family, _, _, _, addr = socket.getaddrinfo(host, 0, type=socket.SOCK_STREAM)[0]
    with socket.socket(family, socket.SOCK_STREAM) as s:
        s.bind(addr)
        return int(s.getsockname()[1])


def _length(m: float) -> str:
    """A grid length as the panel writes it: 10 cm, 1 m, 100 m."""
    return f"{m * 100:g} cm" if m < 1.0 else f"{m:g} m"


def _srgb(linear_rgb) -> tuple[int, int, int]:
    c = np.clip(np.asarray(linear_rgb, dtype=np.float64), 0.0, 1.0)
    return tuple(int(round(255 * v)) for v in np.where(c <= 0.0031308, 12.92 * c, 1.055 * c ** (1 / 2.4) - 0.055))


def _decimate(k: int, n_max: int) -> np.ndarray:
    """Indices 0..k (inclusive) thinned to at most `n_max`, always keeping k."""
    if k + 1 <= n_max:
        return np.arange(k + 1)
    return np.unique(np.r_[np.linspace(0, k, n_max - 1).astype(np.int64), k])


def _segments(points: np.ndarray) -> np.ndarray:
    """(n, 3) polyline -> (n - 1, 2, 3) segments for viser."""
    return np.stack([points[:-1], points[1:]], axis=1)


def grid_cell_m(extent_m: float) -> float:
    """The orbit-plane grid's cell, m: 10 cm for an approach within 10 m, else the power of ten that keeps about
    a hundred cells across the path (its sections are ten cells)."""
    if extent_m <= 10.0:
        return 0.1
    return float(10.0 ** math.floor(math.log10(extent_m / 10.0)))


def corridor_segments(port_m: np.ndarray, half_angle_deg: float, range_m: float, n_sides: int = 32) -> np.ndarray:
    """(k, 2, 3) line segments of the approach corridor: the cone of `half_angle_deg` about the docking axis (the
    direction of `port_m` from the CW origin) with its apex at the port, out to `range_m` from it; its rim at that
    range and at half of it, and eight of its generators."""
    axis = port_m / np.linalg.norm(port_m)
    u = np.cross(axis, [0.0, 0.0, 1.0])
    u = u / np.linalg.norm(u)
    w = np.cross(axis, u)
    half = math.radians(half_angle_deg)
    phi = np.linspace(0.0, 2 * math.pi, n_sides + 1)
    ring = np.cos(half) * axis + np.sin(half) * (np.cos(phi)[:, None] * u + np.sin(phi)[:, None] * w)  # unit directions
    segs = [_segments(port_m + d * ring) for d in (range_m, 0.5 * range_m)]
    segs.append(np.stack([np.broadcast_to(port_m, (8, 3)), port_m + range_m * ring[:-1:n_sides // 8][:8]], axis=1))
    return np.concatenate(segs)


def _from_rotation(rot: np.ndarray) -> np.ndarray:
    from proxops.scene.tree import matrix_to_quat

    return matrix_to_quat(rot)


# viser's camera frustum looks along its +z with -y up (OpenCV); our body boresight is +x, +z up.
_CAM_FROM_BODY_WXYZ = _from_rotation(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]))


def page_origins(host: str, port: int) -> list[str]:
    """The ``Origin`` values of the viewer's own page (the websocket refuses any other with HTTP 403)."""
    names = dict.fromkeys([host, "127.0.0.1", "localhost", "[::1]"])
    return [f"http://{h}:{port}" for h in names]


@contextlib.contextmanager
def _only_origins(origins: list[str]):
    """While viser starts its server: its websocket accepts only connections from `origins` (or none given, as
    from a non-browser client), so a page of another site open in the user's browser cannot drive the viewer."""
    import websockets.asyncio.server as ws

    serve = ws.serve

    def checked(*args, **kwargs):
        kwargs.setdefault("origins", [*origins, None])
        return serve(*args, **kwargs)

    ws.serve = checked
    try:
        yield
    finally:
        ws.serve = serve


SPEEDS = (1.0, 5.0, 10.0, 25.0, 100.0)
"""The playback speeds the viewer's menu offers (with --speed's own value among them)."""


def speed_choices(speed: float) -> tuple[str, ...]:
    """The speed menu's entries: `SPEEDS` and `speed` (the --speed value), in order, as ``"<factor>x"``."""
    return tuple(f"{v:g}x" for v in sorted({*SPEEDS, float(speed)}))


class SceneViewer:
    """Serve one trial on a viser server.

    Parameters
    ----------
    track : the trial's steps.
    host, port : where to listen (127.0.0.1 by default; port 0 picks a free one).
    live : play from the first step in real time when the page opens (live view)
        instead of waiting at the chosen step (replay).
    state_file : if given, a JSON file rewritten at every shown step with the scene
        tree as the server holds it and the truth state of that step (for tests).
    source : a `LiveTrial`, or None. Live view: the engine steps the trial as it
        plays (pause, step and speed act on the simulation itself); `track` is
        then the source's track so far.
    hold_points : (name, (3,) LVLH m) of the hold points to mark (a study's start
        groups, `proxops.viewer.track.hold_points`); the approach corridor and the
        keep-out sphere are drawn from the trial's profile.
    """

    def __init__(
        self,
        track: TrialTrack,
        *,
        host: str = "127.0.0.1",
        port: int = 0,
        live: bool = False,
        speed: float = 1.0,
        start_step: int = 0,
        camera: str = "overview",
        state_file: str | Path | None = None,
        target_model=None,
        source=None,
        hold_points: list[tuple[str, np.ndarray]] = (),
    ):
        import viser

        if len(track) == 0:
            raise ValueError("the trial has no recorded steps")
        self.source = source
        self.track = track if source is None else source.track
        track = self.track
        self.tree: SceneTree = rpo_scene(track.port_lvlh_m)
        self.state_file = None if state_file is None else Path(state_file)
        self.step = -1
        self.speed = float(speed)
        self.playing = bool(live)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._last_heavy = 0.0
        self._heavy_k = -1
        self._handles: dict[str, object] = {}
        self.hold_points = [(str(n), np.asarray(r, dtype=np.float64)) for n, r in hold_points]
        self.references: dict = {}
        """What `_add_safety_references` drew: the keep-out sphere, the approach corridor, the hold points."""
        self.reference_handles: dict[str, object] = {}
        """The viser scene handles of those references, by scene path."""
        if target_model is None:
            from proxops.scene.target import load_target

            target_model = load_target(track.cfg.camera_target)
        self.target_model = target_model

        want = port or free_port(host)
        check_port(host, want)
        self.error: str | None = None
        """Why the live trial stopped (its controller raised), shown in the page; None while it runs."""
        with _only_origins(page_origins(host, want)):
            self.server = viser.ViserServer(host=host, port=want, label="proxops viewer", verbose=False)
        if self.server.get_port() != want:  # viser moves on to the next port when one is taken: we do not
            self.server.stop()
            raise OSError(f"port {want} on {host} is already in use")
        self.server.gui.configure_theme(control_width="large", show_logo=False, show_share_button=False,
                                        brand_color=(45, 110, 200))
        self.server.scene.set_up_direction("+x")  # radial (R-bar) up: the approach comes down onto the port
        self._build_scene()
        self._build_gui()
        if camera not in CAMERAS:
            raise ValueError(f"unknown camera {camera!r}; available: {', '.join(CAMERAS)}")
        self._camera = camera
        self.server.on_client_connect(self._on_connect)
        self.server.on_client_disconnect(self._on_connect)
        self.show(int(np.clip(start_step, 0, self._last_step)))
        self._frame_camera(camera)
        self._player = threading.Thread(target=self._play_loop, name="proxops-viewer-player", daemon=True)
        self._player.start()

    # ------------------------------------------------------------------ scene
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.port}/"

    def _build_scene(self) -> None:
        sc = self.server.scene
        tr = self.track
        # One viser frame per tree node, parents first: the tree is the source of every pose.
        for node in self.tree.walk():
            self._handles[node.path] = sc.add_frame(node.path, show_axes=False, position=node.local.position_m, wxyz=node.local.wxyz)
        self.tree.drain_changed()
        self._structure = self.tree.structure_revision
        self._add_target_geometry()
        # Inspector: body box, camera frustum along the boresight, label.
        body = self.tree.get("/inspector/body").meta
        sc.add_box("/inspector/body/box", color=tuple(body["color"]), dimensions=tuple(body["size_m"]))
        cam = self.tree.get("/inspector/camera").meta
        sc.add_camera_frustum("/inspector/camera/frustum", fov=cam["fov_rad"], aspect=cam["aspect"], scale=0.06,
                              color=(45, 110, 200), wxyz=_CAM_FROM_BODY_WXYZ, thickness=1.5, thickness_units="screen")
        sc.add_label("/inspector/label", "Inspector", position=(0.0, 0.0, 0.05), anchor="bottom-center", font_screen_scale=1.1)
        est = self.tree.get("/estimate").meta
        sc.add_icosphere("/estimate/sphere", radius=est["radius_m"], color=tuple(est["color"]), subdivisions=2, opacity=0.8)
        # Static references: LVLH axes, orbit-plane grid, start marker, capture sphere, scale ruler.
        # LVLH axes beside the target (not through it: they would hide the port), 30 cm long.
        triad = np.array([-0.1143, -0.45, -0.35])
        sc.add_frame("/lvlh", axes_length=0.3, axes_radius=0.004, origin_radius=0.0, position=tuple(triad))
        for text, axis in (("R-bar +x (radial)", 0), ("V-bar +y (along-track)", 1), ("H +z (orbit normal)", 2)):
            pos = np.zeros(3)
            pos[axis] = 0.33
            sc.add_label(f"/lvlh/{text.split()[0]}", text, position=tuple(pos), anchor="center-left", font_screen_scale=0.8)
        extent = float(np.max(np.abs(tr.r_lvlh_m))) if len(tr) else 1.0
        size = max(2.0, 2.0 * math.ceil(1.2 * extent))
        cell = grid_cell_m(extent)
        sc.add_grid("/grid", width=size, height=size, plane="yz", cell_size=cell, section_size=10 * cell, position=(-0.1143, 0, 0),
                    cell_color=(215, 218, 224), section_color=(160, 166, 178), fade_distance=4 * size, shadow_opacity=0.0)
        sc.add_icosphere("/start", radius=0.01, color=(90, 90, 90), position=tuple(tr.r_lvlh_m[0]))
        r0_cm = tr.r_lvlh_m[0] * CM
        sc.add_label("/start/label", f"start ({r0_cm[0]:.0f}, {r0_cm[1]:.0f}, {r0_cm[2]:.0f}) cm",
                     position=(0.03, 0.0, 0.0), anchor="bottom-center", font_screen_scale=0.9)
        prof = tr.cfg.resolved_profile()
        capture_m = prof.capture_l1_m if prof.capture_l1_m is not None else prof.capture_radius_m
        sc.add_icosphere("/target/port/capture", radius=capture_m, color=(214, 137, 16), opacity=0.35, subdivisions=3)
        self._add_safety_references(prof)
        self._add_ruler()
        self._add_time_ticks()
        # Trajectories: the whole truth path faint, the travelled part solid, the estimate thin red.
        if self.source is None:  # live: the whole path is known once the trial has ended
            self._add_full_path()

    def _add_full_path(self) -> None:
        tr = self.track
        full = tr.r_lvlh_m[_decimate(len(tr) - 1, _LINE_POINTS)]
        if len(full) > 1:
            self.server.scene.add_line_segments("/paths/truth_full", _segments(full), colors=(175, 190, 215), thickness=1.5,
                                                thickness_units="screen")

    def _add_safety_references(self, prof) -> None:
        """The keep-out sphere about the CW origin, the approach corridor (the cone of `approach_cone_deg` about the
        docking axis, from the port out to `approach_cone_range_m`) and the hold points, as `references` records."""
        sc = self.server.scene
        port = np.asarray(self.track.port_lvlh_m, dtype=np.float64)
        add = self.reference_handles.__setitem__
        if prof.keepout_radius_m:
            add("/references/keepout", sc.add_icosphere("/references/keepout", radius=float(prof.keepout_radius_m),
                                                        color=(192, 57, 43), opacity=0.18, subdivisions=3))
            self.references["keepout"] = {"center_m": [0.0, 0.0, 0.0], "radius_m": float(prof.keepout_radius_m)}
        if prof.approach_cone_range_m > 0:
            segments = corridor_segments(port, float(prof.approach_cone_deg), float(prof.approach_cone_range_m))
            add("/references/corridor", sc.add_line_segments("/references/corridor", segments, colors=(42, 157, 75),
                                                             thickness=1.5, thickness_units="screen"))
            self.references["corridor"] = {"apex_m": port.tolist(), "axis": (port / np.linalg.norm(port)).tolist(),
                                           "half_angle_deg": float(prof.approach_cone_deg),
                                           "range_m": float(prof.approach_cone_range_m), "n_segments": len(segments)}
        self.references["hold_points"] = []
        for i, (name, r_m) in enumerate(self.hold_points):
            radius = max(0.01, 0.004 * float(np.linalg.norm(r_m)))  # visible from the overview of a far approach
            add(f"/references/hold_{i}", sc.add_icosphere(f"/references/hold_{i}", radius=radius, color=(20, 20, 20),
                                                          position=tuple(r_m), subdivisions=2))
            sc.add_label(f"/references/hold_{i}/label", f"hold point {name}", position=(0.0, 0.0, 1.5 * radius),
                         anchor="bottom-center", font_screen_scale=0.9)
            self.references["hold_points"].append({"name": name, "r_lvlh_m": r_m.tolist(), "radius_m": radius})

    def _add_time_ticks(self, k: int | None = None) -> None:
        """A dot on the truth path every 10 s (up to step k): speed along the path at a glance."""
        tr = self.track
        dt = tr.cfg.resolved_profile().dt_s
        every = max(1, int(round(10.0 / dt)))
        pts = tr.r_lvlh_m[: None if k is None else k + 1 : every]
        self.server.scene.add_point_cloud("/paths/ticks_10s", pts.astype(np.float32), colors=(30, 60, 120), point_size=0.008,
                                          point_shape="circle")

    def _add_target_geometry(self) -> None:
        sc = self.server.scene
        model = self.target_model
        mats = {m.name: m for m in model.materials}
        for b in model.boxes:
            sc.add_box(f"/target/model/{b.name}", color=_srgb(mats[b.material].diffuse_rgb),
                       dimensions=tuple(2 * np.asarray(b.half_size_m)), position=tuple(b.center_m))
        along_x = (math.cos(math.pi / 4), 0.0, math.sin(math.pi / 4), 0.0)  # cylinder axis z -> x
        for m in model.markers:
            sc.add_cylinder(f"/target/model/marker_{m.name}", radius=0.5 * m.diameter_m, height=0.002,
                            color=_srgb(mats[m.material].diffuse_rgb), position=tuple(m.center_m), wxyz=along_x)
        half = max(max(b.half_size_m) for b in model.boxes)
        sc.add_label("/target/label", "Target", position=(0.0, 0.0, -half - 0.02), anchor="top-center", font_screen_scale=1.1)
        self._port_label_handles = [
            sc.add_label("/target/port/label", "Docking port (capture sphere shaded)", position=(0.02, 0.0, 0.125), anchor="bottom-center",
                         font_screen_scale=0.9)
        ]

    def _add_ruler(self) -> None:
        """A 10 cm ruler with 1 cm ticks beside the port, plus a 1 in tick: the scale at the dock."""
        sc = self.server.scene
        base = np.array([0.01, -0.13, -0.12])  # in the port frame: 1 cm proud of the face, beside the plate's lower edge
        pts = [[base, base + [0, 0.10, 0]]]
        for i in range(11):
            h = 0.012 if i % 5 == 0 else 0.006
            p = base + [0, 0.01 * i, 0]
            pts.append([p, p + [0, 0, h]])
        sc.add_line_segments("/target/port/ruler", np.array(pts), colors=(30, 30, 30), thickness=2.0, thickness_units="screen")
        inch = base + [0, 0, -0.008]
        sc.add_line_segments("/target/port/ruler_in", np.array([[inch, inch + [0, IN_M, 0]]]), colors=(200, 60, 20), thickness=3.0,
                             thickness_units="screen")
        self._port_label_handles.append(sc.add_label("/target/port/ruler/10cm", "10 cm (ticks 1 cm)", position=tuple(base + [0, 0.05, 0.016]), anchor="bottom-center",
                     font_screen_scale=0.8))
        self._port_label_handles.append(sc.add_label("/target/port/ruler/1in", "1 in", position=tuple(inch + [0, IN_M / 2, -0.004]), anchor="top-center",
                     font_screen_scale=0.8))

    # ------------------------------------------------------------------ GUI
    def _build_gui(self) -> None:
        gui = self.server.gui
        tr = self.track
        cfg = tr.cfg
        r0 = tr.r_lvlh_m[0] * CM
        filt = {"none": "no filter", "kalman": "Kalman filter"}.get(cfg.filter, cfg.filter)
        extent = float(np.max(np.abs(tr.r_lvlh_m))) if len(tr) else 1.0
        with gui.add_folder("Trial"):
            gui.add_markdown(
                f"**{cfg.arch}** controller · `{cfg.profile}` profile · {cfg.sensor} sensor · {filt}  \n"
                f"trial {tr.trial}, start ({r0[0]:.0f}, {r0[1]:.0f}, {r0[2]:.0f}) cm"
            )
            self._outcome_md = gui.add_markdown(self._outcome_text())
            gui.add_markdown(
                "<small>blue: truth path, dots every 10 s · red: navigation estimate · "
                "orange sphere at the port: capture region · red sphere: keep-out sphere · green cone: approach corridor · "
                f"black spheres: hold points · ruler at the port: 10 cm, ticks 1 cm · grid: {_length(grid_cell_m(extent))} cells, "
                f"{_length(10 * grid_cell_m(extent))} sections</small>"
            )
        self._error_md = None  # the live trial's error, added to the panel when there is one
        with gui.add_folder("Now"):
            self._now_md = gui.add_markdown("")
        with gui.add_folder("Playback"):
            self._play_btn = gui.add_button("Pause" if self.playing else "Play")
            self._play_btn.on_click(lambda _: self.toggle_play())
            with gui.add_folder("Step", expand_by_default=True):
                back = gui.add_button("◀ step")
                fwd = gui.add_button("step ▶")
            back.on_click(lambda _: self._user_step(-1))
            fwd.on_click(lambda _: self._user_step(+1))
            self._speed = gui.add_dropdown("Speed", speed_choices(self.speed), initial_value=f"{self.speed:g}x")
            self._speed.on_update(lambda _: setattr(self, "speed", float(self._speed.value[:-1])))
            self._slider = gui.add_slider("Step", 0, max(self._last_step, 1), 1, 0)
            self._slider.on_update(self._on_slider)
        with gui.add_folder("Camera"):
            for name in CAMERAS:
                btn = gui.add_button({"overview": "Overview", "port": "Port close-up", "follow": "Inspector and port"}[name])
                btn.on_click(lambda ev, n=name: self._frame_camera(n, ev.client))
            self._port_labels = gui.add_checkbox("Labels at the port", initial_value=False, hint="Docking port and ruler labels (on with the port close-up)")
            self._port_labels.on_update(lambda _: self._set_port_labels(self._port_labels.value))
        self._camera_feed = None
        if "camera" in cfg.sensor:
            with gui.add_folder("Inspector camera"):
                handle = gui.add_image(np.zeros((CAMERA_VIEW_PX[1], CAMERA_VIEW_PX[0], 3), np.uint8), label="lights on", format="jpeg")
            self._camera_feed = _CameraFeed(handle, cfg.camera_target)
            self._camera_feed.start()
        with gui.add_folder("Plots"):
            common = dict(scales={"x": {"time": False}}, aspect=2.0)
            self._plots = {
                "range": gui.add_uplot(self._plot_data(0, "range"), ({"label": "t (s)"}, {"label": "range to port (cm)", "stroke": "#2d6ec8", "width": 2}),
                                       title="Range to port", **common),
                "speed": gui.add_uplot(self._plot_data(0, "speed"), ({"label": "t (s)"}, {"label": "speed (cm/s)", "stroke": "#d68910", "width": 2}),
                                       title="Speed", **common),
                "dv": gui.add_uplot(self._plot_data(0, "dv"), ({"label": "t (s)"}, {"label": "ΔV Σ|Δv|₂ (cm/s)", "stroke": "#c0392b", "width": 2}),
                                    title="Cumulative ΔV", **common),
            }

    @property
    def _last_step(self) -> int:
        """The last step that can be shown: the recorded end, or (live, undecided) the time limit."""
        if self.source is not None and not self.source.finished and self.error is None:
            return self.source.max_steps
        return len(self.track) - 1

    def _outcome_text(self) -> str:
        tr = self.track
        if tr.outcome == "running":
            return f"**Outcome: not decided yet** (live, limit {self.source.max_steps * tr.cfg.resolved_profile().dt_s:.0f} s)"
        return (
            f"**Outcome: {tr.outcome}** at {tr.end_time_s:.1f} s  \n"
            f"ΔV {tr.dv_cum_l2_mps[-1] * CM:.3f} cm/s (Σ L2), {tr.dv_cum_l1_mps[-1] * CM:.3f} cm/s (Σ L1), {tr.burns_cum[-1]} burns"
        )

    def _plot_data(self, k: int, which: str):
        tr = self.track
        idx = _decimate(k, _PLOT_POINTS)
        y = {"range": tr.range_m, "speed": tr.speed_mps, "dv": tr.dv_cum_l2_mps}[which][idx] * CM
        return (tr.t_s[idx], y)

    def _now_text(self, k: int) -> str:
        tr = self.track
        r = tr.r_lvlh_m[k] * CM
        return (
            f"t = **{tr.t_s[k]:.1f} s** (step {k} of {self._last_step})  \n"
            f"{tr.arch_kind}: **{tr.mode_names[tr.mode[k]]}**  \n"
            f"range to port {tr.range_m[k] * CM:.1f} cm · speed {tr.speed_mps[k] * CM:.2f} cm/s  \n"
            f"ΔV so far {tr.dv_cum_l2_mps[k] * CM:.3f} cm/s · {tr.burns_cum[k]} burns{self._dropout_text(k)}  \n"
            f"position ({r[0]:.1f}, {r[1]:.1f}, {r[2]:.1f}) cm"
        )

    def _dropout_text(self, k: int) -> str:
        reason = self.track.dropout[k]
        return f" · no measurement: {reason}" if reason else ""

    # ------------------------------------------------------------------ camera
    def _set_port_labels(self, visible: bool) -> None:
        for h in self._port_label_handles:
            h.visible = visible

    def _frame_camera(self, kind: str, client=None) -> None:
        if hasattr(self, "_port_labels"):
            self._port_labels.value = kind == "port"
            self._set_port_labels(kind == "port")
        tr = self.track
        port = tr.port_lvlh_m
        k = max(self.step, 0)
        if kind == "port":
            look, eye = port.copy(), port + np.array([0.25, -0.55, 0.35])
        elif kind == "follow":
            r = tr.r_lvlh_m[k]
            look = 0.5 * (r + port)
            back = r - port
            dist = max(np.linalg.norm(back), 0.3)
            side = np.cross(back / dist if np.linalg.norm(back) > 0 else [1, 0, 0], [1.0, 0.0, 0.0])
            side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0.0, -1.0, 0.0])
            eye = look + 1.3 * dist * (0.8 * side + 0.4 * np.array([1.0, 0, 0])) + 0.3 * back
        else:  # overview: the whole path and the target, seen across the approach
            pts = np.vstack([tr.r_lvlh_m, [[0.15, 0.15, 0.15], [-0.15, -0.15, -0.15]]])
            lo, hi = pts.min(axis=0), pts.max(axis=0)
            look = 0.5 * (lo + hi)
            radius = 0.5 * np.linalg.norm(hi - lo)
            d = tr.r_lvlh_m[0] - port
            d = d / np.linalg.norm(d) if np.linalg.norm(d) > 0 else np.array([1.0, 0, 0])
            side = np.cross(d, [1.0, 0.0, 0.0])
            side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-6 else np.array([0.0, -1.0, 0.0])
            if side[1] > 0:
                side = -side  # look from -y (behind the target's along-track side) for a left-to-right picture
            view = 0.9 * side + 0.2 * np.array([1.0, 0, 0]) + 0.2 * np.array([0, 0, 1.0])
            view /= np.linalg.norm(view)
            eye = look + view * radius / math.tan(math.radians(50) / 2) * 1.2
        cams = [self.server.initial_camera] if client is None else [client.camera]
        for cam in cams:
            cam.fov = math.radians(50)
            cam.near = 0.002
            cam.far = self._far_m()
            cam.up_direction = (1.0, 0.0, 0.0)
            cam.position = tuple(eye)
            cam.look_at = tuple(look)

    def _far_m(self) -> float:
        """The cameras' far plane, m: 500, or ten times the farthest point of the path or a hold point."""
        pts = [self.track.r_lvlh_m] + [r[None, :] for _, r in self.hold_points]
        return max(500.0, 10.0 * float(max(np.max(np.abs(p)) for p in pts)))

    # ------------------------------------------------------------------ stepping
    def show(self, k: int, *, heavy: bool | None = None) -> None:
        """Show step k: drive the tree from the trial's state, then send the tree's changed poses."""
        with self._lock:
            if self.source is not None and k >= len(self.track) and self.error is None:
                was_running = not self.source.finished
                try:
                    self.track = self.source.advance_to(k)
                except Exception as e:  # noqa: BLE001 - the user's controller: said in the page and the terminal
                    self._stopped(e)
                if was_running and self.source.finished:
                    self._outcome_md.content = self._outcome_text()
                    self._slider.max = max(len(self.track) - 1, 1)
                    self._add_full_path()
            tr = self.track
            k = int(np.clip(k, 0, len(tr) - 1))
            if k == self.step and heavy is None:
                return
            self.step = k
            drive_rpo(self.tree, tr.r_lvlh_m[k], tr.est_r_lvlh_m[k])
            now = time.monotonic()
            do_heavy = heavy if heavy is not None else (not self.playing or now - self._last_heavy > 0.2)
            with self.server.atomic():
                self._sync_tree()
                self._now_md.content = self._now_text(k)
                if do_heavy and k != self._heavy_k:
                    self._update_paths_and_plots(k)
                    self._last_heavy, self._heavy_k = now, k
                    if self._camera_feed is not None:
                        self._camera_feed.request(tr.r_lvlh_m[k])
            if self._slider.value != k:
                self._slider_guard = True
                self._slider.value = k
                self._slider_guard = False
            self._write_state()

    def _stopped(self, e: Exception) -> None:
        """The live trial's engine raised (a plugin controller): stop playing, say why in the page and on stderr."""
        self.track = self.source.track
        self.error = f"{type(e).__name__}: {e}" if not isinstance(e, ValueError) else str(e)
        self.playing = False
        self._play_btn.label = "Play"
        self._slider.max = max(len(self.track) - 1, 1)
        print(f"proxops view: the live trial stopped after step {len(self.track) - 1}: {self.error}", file=sys.stderr,
              flush=True)
        self._error_md = self.server.gui.add_markdown(f"**The live trial stopped** after step {len(self.track) - 1}:  \n"
                                                      f"{html.escape(self.error)}", order=-1.0)  # first in the panel
        for client in self.server.get_clients().values():
            client.add_notification("The live trial stopped", self.error, color="red", auto_close_seconds=None)

    def _sync_tree(self) -> None:
        if self.tree.structure_revision != self._structure:
            raise RuntimeError("the scene tree was re-structured while served; restart the viewer")  # not needed by the RPO scene
        for path in self.tree.drain_changed():
            node = self.tree.get(path)
            h = self._handles[path]
            h.position = node.local.position_m
            h.wxyz = node.local.wxyz

    def _update_paths_and_plots(self, k: int) -> None:
        tr = self.track
        sc = self.server.scene
        if self.source is not None:  # live: the path so far grows as the engine steps
            self._add_time_ticks(k)
        idx = _decimate(k, _LINE_POINTS)
        if len(idx) > 1:
            sc.add_line_segments("/paths/truth", _segments(tr.r_lvlh_m[idx]), colors=(45, 110, 200), thickness=3.0, thickness_units="screen")
            sc.add_line_segments("/paths/estimate", _segments(tr.est_r_lvlh_m[idx]), colors=(220, 40, 60), thickness=1.2,
                                 thickness_units="screen")
        for name, plot in self._plots.items():
            plot.data = self._plot_data(k, name)

    def _write_state(self) -> None:
        if self.state_file is None:
            return
        tr = self.track
        k = self.step
        state = {
            "step": k,
            "t_s": float(tr.t_s[k]),
            "trial": tr.trial,
            "r_lvlh_m": tr.r_lvlh_m[k].tolist(),
            "est_r_lvlh_m": tr.est_r_lvlh_m[k].tolist(),
            "mode": tr.mode_names[tr.mode[k]],
            "outcome": tr.outcome,
            "error": self.error,
            "clients": len(self.server.get_clients()),
            "references": self.references,
            "port": self.port,
            "tree": self.tree.to_dict(),
        }
        tmp = self.state_file.with_name(self.state_file.name + ".tmp")
        tmp.write_text(json.dumps(state))
        os.replace(tmp, self.state_file)

    # ------------------------------------------------------------------ controls
    def _on_connect(self, client) -> None:  # and on disconnect: keep the client count in the state file current
        with self._lock:
            self._write_state()
            if self.error is not None and client.client_id in self.server.get_clients():  # a page opened later
                client.add_notification("The live trial stopped", self.error, color="red", auto_close_seconds=None)

    def _on_slider(self, _event) -> None:
        if getattr(self, "_slider_guard", False):
            return
        self.playing = False
        self._play_btn.label = "Play"
        self.show(int(self._slider.value), heavy=True)

    def _user_step(self, delta: int) -> None:
        self.playing = False
        self._play_btn.label = "Play"
        self.show(self.step + delta, heavy=True)

    def toggle_play(self) -> None:
        if not self.playing and self.step >= self._last_step:
            self.show(0, heavy=True)
        self.playing = not self.playing
        self._play_btn.label = "Pause" if self.playing else "Play"

    def _play_loop(self) -> None:
        dt = self.track.cfg.resolved_profile().dt_s
        last = time.monotonic()
        carry = 0.0
        while not self._stop.wait(1 / 30):
            now = time.monotonic()
            elapsed, last = now - last, now
            if not self.playing:
                carry = 0.0
                continue
            carry += elapsed * self.speed / dt
            n = int(carry)
            if n:
                carry -= n
                self.show(self.step + n)
                if self.step >= self._last_step:
                    self.playing = False
                    self._play_btn.label = "Play"
                    self.show(self.step, heavy=True)

    def close(self) -> None:
        self._stop.set()
        self._player.join(timeout=2)
        if self._camera_feed is not None:
            self._camera_feed.stop()
        self.server.stop()


CAMERA_VIEW_PX = (480, 270)
"""Size of the inspector-camera image in the panel (the 1600 x 900 frame, downscaled)."""


class _CameraFeed(threading.Thread):
    """Renders what the inspector's camera sees at the shown step, on its own thread.

    The thread owns its GL context (EGL contexts are per thread) and renders only the
    latest requested position, so a fast playback never queues work. Where no EGL
    context can be made the panel says so and the viewer runs on.
    """

    def __init__(self, handle, target_path: str | None = None):
        super().__init__(daemon=True, name="proxops-camera-feed")
        self._handle = handle
        self._target_path = target_path
        self._want = None
        self._cv = threading.Condition()
        self._stopped = False

    def request(self, r_lvlh_m) -> None:
        with self._cv:
            self._want = np.array(r_lvlh_m, dtype=np.float64)
            self._cv.notify()

    def stop(self) -> None:
        with self._cv:
            self._stopped = True
            self._cv.notify()
        self.join(timeout=2)

    def run(self) -> None:
        import cv2

        from proxops.truth.camera.sensor import CameraSensor

        sensor = CameraSensor(model_path=self._target_path)
        while True:
            with self._cv:
                while self._want is None and not self._stopped:
                    self._cv.wait()
                if self._stopped:
                    break
                r, self._want = self._want, None
            try:
                on, _ = sensor.render_pair(r)
            except RuntimeError as exc:  # no EGL here
                self._handle.label = f"camera unavailable: {exc}"[:120]
                return
            self._handle.image = cv2.resize(on, CAMERA_VIEW_PX, interpolation=cv2.INTER_AREA)
        renderer = sensor._renderer
        if renderer is not None:
            renderer.release()
