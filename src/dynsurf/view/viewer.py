"""The interactive browser viewer: a viser server streaming the animated mesh to three.js.

One animation (a character's Player, or a dataset's capture) is shared by every connected
browser: they all see the same character, and a button pressed in one moves it for all. Only
the camera is per browser (each has its own "follow" switch). The viewer's page and scripts
are served by viser from its installed package, so it works offline and over an SSH tunnel.

Each output frame is one `step()` of the source and one in-place vertex update of a single
mesh (viser sends the new positions; the client rewrites its GL buffer and recomputes normals).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import io
import socket
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from dynsurf.errors import DynsurfError, InvalidValueError
from dynsurf.synth import ui_rules
from dynsurf.synth.ui_rules import (
    CIRCLE_DRAWN_POINTS,
    CIRCLE_RADIUS,
    LAP_FRACTION,
    LAP_POINTS,
    READOUT_PERIOD_S,
    FollowCamera,
)
from dynsurf.view.viewer_scene import (
    Ground,
    circle_arc,
    circle_path,
    frame_rgb8,
    mesh_vertices,
    motion_colours,
    path_segments,
)
from dynsurf.view.viewer_source import AnimationSource, SourceFrame
from dynsurf.view.viewer_steer import add_steer_controls

#: the up directions viser accepts that the ground can have
UpDirection = Literal["+x", "+y", "+z"]


def _xyz(v: np.ndarray) -> tuple[float, float, float]:
    """A `(3,)` array as the float triple viser's scene calls take."""
    return float(v[0]), float(v[1]), float(v[2])


# the UI rules shared with the web page (readout period, circles, the follow camera, the path
# motion) live in synth/ui_rules.py

# the hemisphere light that stands in for an environment map (see Viewer._set_lighting)
SKY_COLOUR = (255, 255, 255)
GROUND_COLOUR = (150, 150, 150)
SKY_INTENSITY = 3.0


def serve_message(url: str, host: str, port: int) -> str:
    """What to tell the user: the URL, and how to reach it from another machine."""
    lines = [f"dynsurf viewer: open {url} in a browser (Ctrl-C to stop)"]
    if host in ("127.0.0.1", "localhost", "::1"):
        lines.append(
            f"  on a remote machine? forward the port first: "
            f"ssh -L {port}:localhost:{port} {socket.gethostname()}  then open "
            f"http://localhost:{port}"
        )
    return "\n".join(lines)


class ViewerStartError(DynsurfError):
    """The viewer's server cannot listen where asked (bad port or host, ports in use)."""


#: how many ports after the requested one are tried when it is taken
PORT_TRIES = 50
_LOOPBACK_NAMES = ("localhost", "127.0.0.1", "::1", "[::1]")


def bind_port(host: str, port: int) -> int:
    """The port the viewer will listen on: `port`, or the next free one when it is taken
    (at most PORT_TRIES further); 0 lets the system pick. Checked by binding a socket here,
    so a bad port, an address that is not this machine's, or no free port is one clear
    ViewerStartError before the server starts (viser would otherwise wait forever)."""
    if isinstance(port, bool) or not isinstance(port, int) or not 0 <= port <= 65535:
        raise ViewerStartError(f"port {port} is out of range (0-65535; 0 = any free port)")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    except (socket.gaierror, UnicodeError) as e:
        raise ViewerStartError(f"cannot listen on host {host!r}: {e}") from e
    family, _, _, _, addr = infos[0]
    last = port if port == 0 else min(port + PORT_TRIES, 65535)
    for p in range(port, last + 1):
        with socket.socket(family, socket.SOCK_STREAM) as s:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as asyncio's server does
            try:
                s.bind((addr[0], p, *addr[2:]))
            except OSError as e:
                if e.errno == errno.EADDRINUSE:
                    continue
                why = ("it is not an address of this machine"
                       if e.errno == errno.EADDRNOTAVAIL else (e.strerror or str(e)))
                raise ViewerStartError(f"cannot listen on {host}:{p}: {why}") from e
            return p
    raise ViewerStartError(f"cannot listen on {host}: ports {port}-{last} are all in use")


def origin_allowed(origin: str | None, host_header: str | None, bind_host: str) -> bool:
    """Whether a WebSocket handshake may drive the viewer (Cross-Site WebSocket Hijacking
    and DNS-rebinding defence). A browser always sends `Origin`; it must be this server's
    own origin (`http://` + the `Host` header), so a page on another site the user visits
    cannot connect. On a loopback bind the `Host` must also be a loopback name (a rebound
    `evil.example` resolving to 127.0.0.1 is refused). No `Origin` at all is a non-browser
    client (a script on this machine), which is allowed."""
    from urllib.parse import urlsplit

    if origin is None:
        return True
    if not host_header:
        return False
    try:
        o = urlsplit(origin)
        h = urlsplit(f"//{host_header}")
        o_port, h_port = o.port, h.port
    except ValueError:
        return False
    if o.scheme not in ("http", "https") or o.hostname is None:
        return False
    if (o.hostname, o_port or (443 if o.scheme == "https" else 80)) != (
            h.hostname, h_port or 80):
        return False
    if bind_host in _LOOPBACK_NAMES or bind_host.startswith("127."):
        return h.hostname in ("localhost", "::1") or (h.hostname or "").startswith("127.")
    return True


def _guard_origin(server: Any, bind_host: str) -> None:
    """Close, before any message is sent or read, every WebSocket whose handshake fails
    `origin_allowed`. viser (1.1) has no option for this and builds its `websockets` server
    internally, so the check is the first connect callback of its infra server
    (`_websock_server`), which runs after the handshake and before the client's message
    producer and consumer start; tests/test_untrusted_artifacts.py drives it with a real
    websocket client so a viser upgrade that moves this hook fails loudly."""
    infra = server._websock_server

    async def check(client: Any) -> None:
        conn = infra._live_connections.get(client.client_id)
        if conn is None or conn.request is None:
            return
        headers = conn.request.headers

        def one(name: str) -> str | None:  # a repeated header is refused ("")
            values = headers.get_all(name)
            return (values[0] if len(values) == 1 else "") if values else None

        if not origin_allowed(one("Origin"), one("Host"), bind_host):
            await conn.close(1008, "origin not allowed")

    infra._client_connect_cb.insert(0, check)


def _quiet() -> contextlib.AbstractContextManager[object]:
    return contextlib.redirect_stdout(io.StringIO())


@dataclass
class ViewerStats:
    """Server-side timing of the animation loop."""

    frames: int = 0  # frames shown since start
    fps: float = 0.0  # frames shown per second, over the last second or so
    step_ms: float = 0.0  # mean time of one source step (decode + blend + root)
    send_ms: float = 0.0  # mean time to queue the mesh update for the browsers

    def text(self) -> str:
        return f"{self.fps:.1f} fps · step {self.step_ms:.1f} ms · send {self.send_ms:.1f} ms"


class Viewer:
    """Serve `source` on http://host:port; `start()` runs the animation in a thread."""

    def __init__(
        self,
        source: AnimationSource,
        *,
        host: str = "127.0.0.1",
        port: int = 8080,
        display_fps: float | None = None,
        title: str = "dynsurf",
        blas_threads: int | None = 1,
    ):
        import viser
        from threadpoolctl import threadpool_limits

        port = bind_port(host, port)  # a clear error now, not a server that never starts
        self.source = source
        self.display_fps = float(display_fps or min(max(source.fps, 1.0), 60.0))
        self.speed = 1.0
        self.playing = True
        self.stats = ViewerStats()
        self.last_frame: SourceFrame | None = None
        self.error: Exception | None = None  # what stopped playback, if anything did
        # (state, source motion, target motion, blend weight, colour) of recent frames shown
        self.history: deque[tuple[str, str, str, float, tuple[int, int, int]]] = deque(
            maxlen=600
        )
        self.colours = motion_colours(source.motions)
        self._lock = threading.RLock()  # guards the source: GUI callbacks vs the loop
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._shown: deque[float] = deque(maxlen=120)
        self._step_ms: deque[float] = deque(maxlen=120)
        self._send_ms: deque[float] = deque(maxlen=120)
        self._last_readout = 0.0
        self._last_colour: tuple[int, int, int] | None = None
        self.follow_camera = True
        self._path_points: list[np.ndarray] = []  # ground points clicked by a user
        self._circle: tuple[np.ndarray, float] | None = None  # centre, radius while circling

        # One frame's decode is a small matrix product: BLAS threads only add overhead, and on
        # a busy machine (a browser rendering on the same cores) they made a full-resolution
        # step 10-50x slower (benchmarks/viewer_fps.py). Limited while the viewer lives.
        self._blas = None if blas_threads is None else threadpool_limits(blas_threads, "blas")
        with self._lock:
            first = source.step()
            source.reset()
        self.ground = Ground.from_vertices(first.vertices, source.up_axis)

        with _quiet():  # viser prints its own banner; `dynsurf play` prints a better one
            self.server = viser.ViserServer(host=host, port=port, label=title, verbose=False)
        _guard_origin(self.server, host)
        self.server.gui.configure_theme(
            control_layout="floating", show_share_button=False, dark_mode=False
        )
        self._build_scene(first)
        self._build_gui()

    # -- public ------------------------------------------------------------------------

    @property
    def port(self) -> int:
        return int(self.server.get_port())

    @property
    def host(self) -> str:
        return str(self.server.get_host())

    @property
    def url(self) -> str:
        host = self.host
        if ":" in host:  # an IPv6 address goes in brackets (RFC 3986), else the URL is broken
            host = f"[{host.strip('[]')}]"
        return f"http://{host}:{self.port}"

    @property
    def current_motion(self) -> str:
        with self._lock:
            return self.source.current_motion

    def request(self, motion: str) -> None:
        """Ask the character for `motion` (the Player blends into it along the graph)."""
        with self._lock:
            self.source.request(motion)

    def follow(
        self,
        points_xy: np.ndarray,
        actions: list[tuple[float, str]] | None = None,
        motion: str | None = None,
    ) -> None:
        """Walk the character along ground points `(K, 2)` in `motion` (default: a travelling
        one), doing each (fraction, motion) action on the way: the Player's path following."""
        if not self.can_follow:
            raise InvalidValueError(
                "this source cannot follow paths (raw capture has no motion graph)")
        points = np.asarray(points_xy, dtype=np.float64)
        with self._lock:
            self.source.follow(points, actions or [], motion or self.path_motion)  # type: ignore[attr-defined]
        self._draw_path(points)

    @property
    def path_motion(self) -> str:
        """The motion paths are walked in (`ui_rules.path_motion`): walk if there is one, else
        the current motion."""
        return ui_rules.path_motion(self.source.motions, self.current_motion)

    @property
    def clicked_points(self) -> np.ndarray:
        """Ground points `(K, 2)` clicked so far in path mode (not yet followed)."""
        return np.array(self._path_points, dtype=np.float64).reshape(-1, 2)

    @property
    def can_follow(self) -> bool:
        return callable(getattr(self.source, "follow", None))

    def start(self) -> Viewer:
        """Run the animation loop in a background thread."""
        if self._thread is None:
            self._thread = threading.Thread(target=self._loop, name="dynsurf-viewer", daemon=True)
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5)
            self._thread = None
        with _quiet():
            self.server.stop()
        if self._blas is not None:
            self._blas.restore_original_limits()
            self._blas = None

    def __enter__(self) -> Viewer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def wait(self) -> None:
        """Block until interrupted (Ctrl-C) or stopped."""
        while not self._stop.wait(0.5):
            pass

    def advance(self) -> SourceFrame:
        """Step the source once and show the frame (the loop's body; also used by benchmarks)."""
        t0 = time.perf_counter()
        with self._lock:
            frame = self.source.step()
        t1 = time.perf_counter()
        self._show(frame)
        t2 = time.perf_counter()
        self._step_ms.append((t1 - t0) * 1e3)
        self._send_ms.append((t2 - t1) * 1e3)
        self._shown.append(t2)
        self.stats.frames += 1
        return frame

    # -- scene and GUI -----------------------------------------------------------------

    def _build_scene(self, first: SourceFrame) -> None:
        g = self.ground
        scene = self.server.scene
        # A new browser gets the scene as the messages below, in this order, and draws from the
        # first batch that holds the character: the view, the light and the up direction come
        # before any geometry, so that first frame is already framed and lit as it stays.
        scene.set_up_direction(g.up_direction)
        self._set_initial_camera()
        self._set_lighting()
        # Everything lives under /world; camera follow slides /world under a still camera, so
        # a user's own orbiting is never fought by the server moving their camera.
        self.world = scene.add_frame("/world", show_axes=False)
        grid_pos = np.zeros(3)
        grid_pos[g.up] = g.height
        cell = g.cell_size
        scene.add_grid(
            "/world/ground",
            width=cell * 120,
            height=cell * 120,
            infinite_grid=True,  # the character may walk anywhere
            plane=g.grid_plane,
            cell_size=cell,
            section_size=cell * 4,
            position=_xyz(grid_pos),
            fade_distance=g.size * 30,
        )
        self._path_handle: Any = None
        self._offset = anchor = self._horizontal_centre(first)
        self._camera = FollowCamera(self._offset, g.size)
        self.world.position = _xyz(-self._offset)
        self.mesh = scene.add_mesh_simple(
            "/world/character",
            mesh_vertices(first.vertices, anchor),
            self.source.faces,
            color=frame_rgb8(first, self.colours),
            material="standard",
            position=_xyz(anchor),
        )

    def _set_initial_camera(self) -> None:
        """Every browser's starting view (and its "reset view"): from above and to the side,
        on the character's middle, which camera follow keeps at the origin."""
        g = self.ground
        look = np.zeros(3)
        look[g.up] = g.height + 0.5 * g.size
        self.server.initial_camera.look_at = _xyz(look)
        self.server.initial_camera.position = _xyz(look + self._camera_offset())

    def _set_lighting(self) -> None:
        """Light that is there from the first frame: viser's two default directional lights and
        a sky/ground hemisphere light, with no environment map. viser's default map loads
        asynchronously in the browser (seconds with software WebGL) and until then keeps the
        whole canvas at 5% opacity: a washed-out, nearly invisible character, then a darker
        one, then the lit one. The hemisphere light stands in for the map's diffuse light."""
        scene = self.server.scene
        scene.configure_environment_map(hdri=None)
        sky = np.zeros(3)
        sky[self.ground.up] = 1.0  # a hemisphere light shines from its position to the origin
        self._sky = scene.add_light_hemisphere(
            "/sky", sky_color=SKY_COLOUR, ground_color=GROUND_COLOUR,
            intensity=SKY_INTENSITY, position=_xyz(sky),
        )

    def _camera_offset(self) -> np.ndarray:
        g = self.ground
        a, b = g.horizontal
        off = np.zeros(3)
        off[a], off[b], off[g.up] = 1.5 * g.size, 1.5 * g.size, 0.8 * g.size
        return off

    def _horizontal_centre(self, frame: SourceFrame | None) -> np.ndarray:
        """The point the camera follows, on the ground `(3,)`: the Player's root position, or
        the mesh's middle for raw capture (the origin before the first frame)."""
        if frame is None:
            return np.zeros(3)
        pos = getattr(frame, "position", None)
        c = np.array(pos if pos is not None else frame.vertices.mean(axis=0), dtype=np.float64)
        c[self.ground.up] = 0.0
        return c

    def _build_gui(self) -> None:
        gui = self.server.gui
        self.status_text = gui.add_markdown(self._status_markdown(None))
        self.message_text = gui.add_markdown("")
        with gui.add_folder("Motions"):
            self.motion_buttons = {}
            for m in self.source.motions:
                c = self.colours[m]
                btn = gui.add_button(m, color=(int(c[0]), int(c[1]), int(c[2])))
                btn.on_click(self._guarded(functools.partial(self._motion_button, m)))
                self.motion_buttons[m] = btn
        with gui.add_folder("Playback"):
            self.play_button = gui.add_button("Pause", icon=None)
            self.play_button.on_click(lambda _e: self._toggle_play())
            self.speed_slider = gui.add_slider(
                "Speed", min=0.1, max=2.0, step=0.05, initial_value=1.0
            )
            self.speed_slider.on_update(lambda _e: setattr(self, "speed", self.speed_slider.value))
            reset = gui.add_button("Reset")
            reset.on_click(lambda _e: self._reset())
            follow = gui.add_checkbox("Camera follows character", True)
            follow.on_update(lambda _e: setattr(self, "follow_camera", follow.value))
            self.fps_text = gui.add_markdown("server: starting")
        if self.can_follow:
            with gui.add_folder("Path"):
                self.circle_button = gui.add_button("Walk in circles")
                self.circle_button.on_click(self._guarded(self._toggle_circling))
                self.draw_checkbox = gui.add_checkbox("Click ground to add points", False)
                self.draw_checkbox.on_update(lambda _e: self._set_drawing(self.draw_checkbox.value))
                go = gui.add_button("Follow clicked points")
                go.on_click(self._guarded(self._follow_clicked))
                clear = gui.add_button("Clear points")
                clear.on_click(lambda _e: self._clear_path())
        self.steer_controls = add_steer_controls(self)  # None: the source cannot steer

    def _status_markdown(self, frame: SourceFrame | None) -> str:
        if frame is None:
            return "**Motion:** –"
        if getattr(frame, "state", "play") == "blend":
            w = float(getattr(frame, "blend_weight", 0.0))
            return (
                f"**Motion:** {frame.source_motion} → {frame.target_motion} "
                f"(blend {100 * w:.0f}%)"
            )
        following = " · following the path" if getattr(self.source, "following", False) else ""
        return f"**Motion:** {frame.motion}{following}"

    # -- GUI actions -------------------------------------------------------------------

    def _guarded(self, action: Callable[[], None]) -> Callable[[Any], None]:
        """A GUI callback that shows a refused action (e.g. a dance cannot follow a path) in
        the panel instead of losing it in the server log."""

        def run(_event: Any) -> None:
            try:
                action()
                self.message_text.content = ""
            except (DynsurfError, ValueError) as e:
                self.message_text.content = f"*{e}*"

        return run

    def _motion_button(self, motion: str) -> None:
        self._stop_circling()
        self.request(motion)

    def _toggle_play(self) -> None:
        self.playing = not self.playing
        self.play_button.label = "Pause" if self.playing else "Play"

    def _reset(self) -> None:
        self._stop_circling()
        with self._lock:
            self.source.reset()
        self._clear_path()

    def _toggle_circling(self) -> None:
        """Walk round a circle through the character's position until told otherwise, with a
        jump halfway round each lap if the character can jump."""
        if self._circle is not None:
            self._stop_circling()
            return
        start = self.ground.to_ground(self._horizontal_centre(self.last_frame))
        radius = CIRCLE_RADIUS * self.ground.size
        centre = start - np.array([radius, 0.0])
        self._circle = (centre, radius)
        self._next_lap()
        self._draw_path(circle_path(centre, radius, CIRCLE_DRAWN_POINTS))
        self.circle_button.label = "Stop circling"

    def _next_lap(self) -> None:
        # A lap is LAP_FRACTION of the circle: a path that ends where it starts would count
        # as done before the first step.
        assert self._circle is not None
        centre, radius = self._circle
        here = self.ground.to_ground(self._horizontal_centre(self.last_frame)) - centre
        start = float(np.arctan2(here[1], here[0]))
        arc = circle_arc(centre, radius, start, LAP_FRACTION * 2.0 * np.pi, LAP_POINTS)
        actions = ui_rules.lap_actions(self.source.motions)
        with self._lock:
            self.source.follow(arc, actions, self.path_motion)  # type: ignore[attr-defined]

    def _stop_circling(self) -> None:
        if self._circle is not None:
            self._circle = None
            self.circle_button.label = "Walk in circles"
            self._clear_path()

    def _set_drawing(self, on: bool) -> None:
        scene = self.server.scene
        if on:
            scene.on_click()(self._on_ground_click)
        else:
            scene.remove_click_callback(self._on_ground_click)

    def _on_ground_click(self, event: Any) -> None:
        origin = np.asarray(event.ray_origin) + self._offset  # the view shows /world shifted
        hit = self.ground.hit(origin, np.asarray(event.ray_direction))
        if hit is None:
            return
        self._path_points.append(self.ground.to_ground(hit))
        self._draw_path(np.array(self._path_points))

    def _follow_clicked(self) -> None:
        if len(self._path_points) >= 1:
            self._stop_circling()
            start = self.ground.to_ground(self._horizontal_centre(self.last_frame))
            self.follow(np.vstack([start[None], np.array(self._path_points)]))
            self._path_points = []

    def _clear_path(self) -> None:
        self._path_points = []
        if self._path_handle is not None:
            self._path_handle.remove()
            self._path_handle = None

    def _draw_path(self, points_xy: np.ndarray) -> None:
        if self._path_handle is not None:
            self._path_handle.remove()
            self._path_handle = None
        if len(points_xy) < 2:
            if len(points_xy) == 1:
                self._path_handle = self.server.scene.add_icosphere(
                    "/world/path", radius=0.03 * self.ground.size, color=(40, 40, 40),
                    position=tuple(self.ground.to_world(points_xy[0], 0.01 * self.ground.size)),
                )
            return
        world = self.ground.to_world(points_xy, lift=0.01 * self.ground.size)
        self._path_handle = self.server.scene.add_line_segments(
            "/world/path",
            path_segments(world),
            colors=(40, 40, 40),
            thickness=0.02 * self.ground.size,
        )

    # -- the loop ----------------------------------------------------------------------

    def _loop(self) -> None:
        period = 1.0 / self.display_fps
        next_t = time.perf_counter()
        owed = 0.0  # source frames owed to the display (speed != 1 changes the ratio)
        while not self._stop.is_set():
            if self.playing:
                owed += self.speed * self.source.fps / self.display_fps
                n = int(owed)
                owed -= n
                try:
                    for _ in range(n - 1):  # speed > 1: skip frames, showing only the last
                        with self._lock:
                            self.source.step()
                    if n >= 1:
                        self.advance()
                except Exception as e:  # a broken source must not kill the server silently
                    self._fail(e)
            now = time.perf_counter()
            self._update_readouts(now)
            next_t += period
            if next_t < now - 0.25:  # fell far behind (slow machine): don't try to catch up
                next_t = now
            self._stop.wait(max(0.0, next_t - time.perf_counter()))

    def _fail(self, error: Exception) -> None:
        """Pause on an error from the source, say so in the panel and on stderr."""
        self.error = error
        self.playing = False
        self.play_button.label = "Play"
        self.message_text.content = f"*playback stopped: {type(error).__name__}: {error}*"
        traceback.print_exception(error, file=sys.stderr)

    def _show(self, frame: SourceFrame) -> None:
        self.last_frame = frame
        colour = frame_rgb8(frame, self.colours)
        self.history.append(
            (frame.state, frame.source_motion, frame.target_motion, frame.blend_weight, colour)
        )
        anchor = self._horizontal_centre(frame)
        with self.server.atomic():
            # The root travels as the mesh node's position, the pose as vertices around it. The
            # browser applies node positions (this one and /world's) in the frame they arrive
            # but new vertices a frame or more later: world-space vertices under a moved /world
            # showed the character displaced by that lag (far off, tiny, for a second on load).
            self.mesh.vertices = mesh_vertices(frame.vertices, anchor)
            self.mesh.position = _xyz(anchor)
            if colour != self._last_colour:
                self.mesh.color = colour
                self._last_colour = colour
            self._follow_camera(anchor)

    def _follow_camera(self, anchor: np.ndarray) -> None:
        """Move the view's centre by the follow rule (`ui_rules.FollowCamera`, as the web
        page's): eased towards where the character at `anchor` (3,) will be one time constant
        ahead; with following off, eased back to the world's origin."""
        dt = 1.0 / self.display_fps
        if self.follow_camera:
            self._offset = self._camera.update(anchor, dt)
        else:
            self._camera.track(anchor, dt)
            self._offset = self._camera.ease_to(np.zeros(3), dt)
        self.world.position = _xyz(-self._offset)

    def _update_readouts(self, now: float) -> None:
        if now - self._last_readout < READOUT_PERIOD_S:
            return
        self._last_readout = now
        if self._circle is not None and not getattr(self.source, "following", True):
            try:
                self._next_lap()
            except (DynsurfError, ValueError) as e:
                self._stop_circling()
                self.message_text.content = f"*{e}*"
        shown = [t for t in self._shown if t > now - 1.0]
        if len(shown) >= 2:
            self.stats.fps = (len(shown) - 1) / max(shown[-1] - shown[0], 1e-9)
        elif not self.playing:
            self.stats.fps = 0.0
        if self._step_ms:
            self.stats.step_ms = float(np.mean(self._step_ms))
            self.stats.send_ms = float(np.mean(self._send_ms))
        self.fps_text.content = f"server: {self.stats.text()}"
        self.status_text.content = self._status_markdown(self.last_frame)


def serve_until_interrupted(source: AnimationSource, *, host: str, port: int, title: str) -> None:
    """Serve `source` in the browser, print where, and block until Ctrl-C (then stop cleanly)."""
    import typer

    viewer = Viewer(source, host=host, port=port, title=title)
    try:  # Ctrl-C may come as soon as the URL is printed: everything after is inside the try
        viewer.start()
        typer.echo(serve_message(viewer.url, viewer.host, viewer.port))
        viewer.wait()
    except KeyboardInterrupt:
        pass
    finally:
        viewer.stop()
