"""Meshcat views of arms and runs: live in a browser, or as one self-contained HTML file.

>>> import flexarm as fa, flexarm.scenarios as S
>>> res = S.run("ch5.square_pd")
>>> view = fa.viz.show(fa.load("scara2"), [0.3, 0.5])     # live viewer, prints its URL  # doctest: +SKIP
>>> view = fa.viz.animate(res)                              # the run, at real speed, live  # doctest: +SKIP
>>> fa.viz.save_html(res, "run.html")                       # the same scene, offline  # doctest: +SKIP

The live viewer is meshcat's ZMQ/websocket server running in a thread of this process on ports the OS
reports free (:func:`start_server`); :func:`show` and :func:`animate` share one (:func:`default_viewer`)
unless given ``viewer=``. Nothing needs the network: the page and its scripts come from localhost.

The scene of :func:`animate` (meshcat paths under ``/meshcat``):

``robot/visuals/<geometry>``
    The arm at the link positions ``q1`` (Pinocchio's ``MeshcatVisualizer``; URDF colours and meshes).
``ghost/visuals/<geometry>``
    A translucent copy (alpha ``ghost_alpha``, single colour) at the desired configuration ``ref["q"]``.
``paths/desired``, ``paths/actual``
    The desired (``res.ee_ref``, green) and actual (``res.ee``, red) end-effector paths, as lines.
``rotors/<joint>/stator``, ``rotors/<joint>/rotor``
    The joint deflection made visible: at every joint a disc on the joint axis carries a white *link
    needle* that turns with the link (``q1``) and an orange *motor needle* that turns with the motor,
    at ``q1 + gain (q2 - q1)``. With a rigid joint the needles overlap; their angle is the deflection
    ``q2 - q1`` magnified by ``gain`` (chosen per run so the largest deflection shows as about 45 deg,
    at least 1; reported in the page legend and in ``view.info["deflection_gain"]``). Prismatic joints
    slide the motor needle along the axis instead. The markers are drawn on top of the meshes.

Every sample of the run is a keyframe of one meshcat ``Animation``, decimated to about ``fps`` frames
per second of playback; ``speed`` < 1 is slow motion.

A :class:`RecordingWindow` stands in for meshcat's server: it records every command (``set_object``,
``set_transform``, ``set_property``, ``set_animation``, ``delete``) and writes the static page itself,
so :func:`save_html` needs no server, no port and no network. The page embeds meshcat's viewer
(three.js) and every mesh; its commands are gzip-compressed (``compress=False`` to keep them plain)
and unpacked by the browser's ``DecompressionStream``.
"""

from __future__ import annotations

import base64
import functools
import gzip
import html
import json
import os
import socket
import struct
import threading
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from flexarm.errors import ConfigError
from flexarm.urdf import PLACEHOLDER_SUFFIX

__all__ = [
    "MeshcatView",
    "RecordingWindow",
    "animate",
    "default_viewer",
    "recording_viewer",
    "save_html",
    "show",
    "start_server",
]

ROBOT_ROOT = "robot"
GHOST_ROOT = "ghost"
DESIRED_COLOR = 0x2CA02C
ACTUAL_COLOR = 0xD62728
GHOST_COLOR = 0x3C8CE7
ROTOR_COLOR = 0xFF8C00
LINK_NEEDLE_COLOR = 0xFFFFFF
DISC_COLOR = 0x303030
#: Largest drawn motor-needle angle [rad] (the run's largest deflection is magnified to this).
DEFLECTION_SHOWN = np.pi / 4
MAX_PATH_POINTS = 4000


# ---------------------------------------------------------------------------------------- recording
class RecordingWindow:
    """A stand-in for ``meshcat.visualizer.ViewerWindow`` that records commands instead of sending them.

    ``meshcat.Visualizer(window=RecordingWindow())`` (or :func:`recording_viewer`) behaves like a
    live visualiser; ``commands`` holds every lowered command in order, :meth:`scene` the state a
    browser would end up with, and ``static_html()`` (meshcat's ``Visualizer.static_html``) builds a
    self-contained page from it.
    """

    zmq_url = None
    web_url = None

    def __init__(self):
        self.commands: list[dict] = []
        #: Page options used by :meth:`get_scene` (see :meth:`render_page`).
        self.page: dict = {}

    # -- the ViewerWindow interface
    def send(self, command) -> None:
        """Record one meshcat command (lowered to a dict)."""
        self.commands.append(command.lower())

    def get_scene(self) -> str:
        """The static page (``Visualizer.static_html`` calls this), with the options in ``page``."""
        return self.render_page(**self.page)

    def open(self):
        """Refused: a recording has no server (write its page instead)."""
        raise ConfigError("a RecordingWindow has no server to open: write the page with save_html/static_html")

    def wait(self) -> str:
        """Nothing to wait for: returns ``"ok"`` at once."""
        return "ok"

    def get_image(self):
        """Refused: a recording cannot render (open its page in a browser)."""
        raise ConfigError("a RecordingWindow cannot render images; open its static HTML in a browser")

    def close(self) -> None:
        """Nothing to close."""

    # -- inspection
    def scene(self) -> list[dict]:
        """The commands that rebuild the final scene, in causal order (later writes win, deletes prune)."""
        out: dict[tuple, dict] = {}
        for i, cmd in enumerate(self.commands):
            kind, path = cmd["type"], cmd.get("path", "")
            if kind == "delete":
                pruned = [k for k in out if _under(k[1], path)]
                for key in pruned:
                    del out[key]
                if not pruned and _under(path, "/meshcat"):
                    continue  # deleting what the page never had
                key = ("delete", path)
            elif kind == "set_object":
                # the browser replaces the node's <object>: properties set on the old one are gone
                for key in [k for k in out if k[0] == "set_property" and _under(k[1], path + "/<object>")]:
                    del out[key]
                key = ("set_object", path)
            elif kind == "set_property":
                key = ("set_property", path, cmd["property"])
            elif kind == "set_transform":
                key = ("set_transform", path)
            elif kind == "set_animation":
                key = ("set_animation", "")
            else:
                key = (kind, path, i)
            out.pop(key, None)
            out[key] = cmd
        return list(out.values())

    def transforms(self) -> dict[str, np.ndarray]:
        """path -> last 4x4 transform set on it."""
        return {c["path"]: np.array(c["matrix"], dtype=float).reshape(4, 4).T
                for c in self.scene() if c["type"] == "set_transform"}

    def objects(self) -> dict[str, dict]:
        """path -> the lowered object (three.js JSON) set on it."""
        return {c["path"]: c["object"] for c in self.scene() if c["type"] == "set_object"}

    def properties(self) -> dict[tuple[str, str], object]:
        """(path, property) -> value."""
        return {(c["path"], c["property"]): c["value"] for c in self.scene() if c["type"] == "set_property"}

    def animation(self) -> dict | None:
        """The lowered ``set_animation`` command, if any."""
        anims = [c for c in self.scene() if c["type"] == "set_animation"]
        return anims[-1] if anims else None

    # -- the page
    def render_page(self, *, title: str = "flexarm", manifest: dict | None = None, legend: str | None = None,
             controls: bool = True, compress: bool = True) -> str:
        """A self-contained page: meshcat's viewer (three.js) inline, then the packed scene commands."""
        return static_page(self.scene(), title=title, manifest=manifest, legend=legend, controls=controls,
                           compress=compress)


def _under(path: str, root: str) -> bool:
    root = root.rstrip("/")
    return root == "" or path == root or path.startswith(root + "/")


def recording_viewer():
    """A ``meshcat.Visualizer`` on a :class:`RecordingWindow` (no server, nothing leaves the process)."""
    import meshcat

    return meshcat.Visualizer(window=RecordingWindow())


@functools.cache
def _viewer_js() -> str:
    import meshcat

    path = Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
    return path.read_text(encoding="utf-8").replace("</script", "<\\/script")


_PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
html, body {{ margin: 0; height: 100%; overflow: hidden; background: #000; }}
#meshcat-pane {{ width: 100vw; height: 100vh; overflow: hidden; }}
#flexarm-legend {{ position: fixed; left: 8px; bottom: 8px; padding: 6px 9px; border-radius: 4px;
  font: 12px/1.45 sans-serif; color: #eee; background: rgba(0, 0, 0, 0.55); pointer-events: none; }}
#flexarm-legend b {{ display: inline-block; width: 1.6em; height: 0.35em; vertical-align: middle; }}
#flexarm-error {{ position: fixed; top: 8px; left: 8px; color: #fff; background: #b00; padding: 6px;
  font: 13px sans-serif; }}
{extra_css}
</style>
</head>
<body>
<div id="meshcat-pane"></div>
{legend}
<script type="application/json" id="flexarm-scene">{manifest}</script>
<script>
{viewer_js}
</script>
<script>
(async function () {{
  const viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
  window.viewer = viewer;
  const text = atob("{payload}");
  let bytes = new Uint8Array(text.length);
  for (let i = 0; i < text.length; i++) bytes[i] = text.charCodeAt(i);
  if ({compressed}) {{
    const stream = new Blob([bytes]).stream().pipeThrough(new DecompressionStream("gzip"));
    bytes = new Uint8Array(await new Response(stream).arrayBuffer());
  }}
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  let offset = 0, count = 0;
  while (offset < bytes.length) {{
    const size = view.getUint32(offset, true);
    offset += 4;
    viewer.handle_command_bytearray(bytes.slice(offset, offset + size));
    offset += size;
    count += 1;
  }}
  viewer.set_dirty();
  window.flexarmCommands = count;
  window.flexarmReady = true;
}})().catch(function (err) {{
  window.flexarmError = String(err);
  const box = document.createElement("div");
  box.id = "flexarm-error";
  box.textContent = "flexarm: could not load the scene: " + err;
  document.body.appendChild(box);
}});
</script>
</body>
</html>
"""


def pack_commands(commands: Sequence[dict], compress: bool = True) -> bytes:
    """Length-prefixed (uint32 little endian) msgpack frames, as the page's loader reads them."""
    import umsgpack

    out = bytearray()
    for cmd in commands:
        data = umsgpack.packb(cmd)
        out += struct.pack("<I", len(data)) + data
    return gzip.compress(bytes(out), compresslevel=3, mtime=0) if compress else bytes(out)


def unpack_commands(blob: bytes, compressed: bool = True) -> list[dict]:
    """Inverse of :func:`pack_commands` (for tests and tools)."""
    import umsgpack

    data = gzip.decompress(blob) if compressed else blob
    out, offset = [], 0
    while offset < len(data):
        (size,) = struct.unpack_from("<I", data, offset)
        offset += 4
        out.append(umsgpack.unpackb(data[offset: offset + size]))
        offset += size
    return out


def static_page(commands: Sequence[dict], *, title: str = "flexarm", manifest: dict | None = None,
                legend: str | None = None, controls: bool = True, compress: bool = True) -> str:
    """The page of :meth:`RecordingWindow.render_page` for a list of lowered meshcat commands."""
    payload = base64.b64encode(pack_commands(commands, compress)).decode("ascii")
    info = json.dumps({"generator": "flexarm", "compressed": compress, **(manifest or {})})
    return _PAGE.format(
        title=html.escape(title),
        extra_css="" if controls else ".dg { display: none !important; }",
        legend=f'<div id="flexarm-legend">{legend}</div>' if legend else "",
        manifest=_script_safe(info),
        viewer_js=_viewer_js(),
        payload=payload,
        compressed="true" if compress else "false",
    )


def _script_safe(text: str) -> str:
    """JSON that cannot end or comment out its ``<script>`` element: every ``<``, ``>`` and ``&`` as a JSON
    escape (a name holding ``<!--`` or ``</script>`` used to blank the page)."""
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def write_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` through a temporary file in the same folder and os.replace
    (``flexarm._io.atomic_write``)."""
    from flexarm._io import atomic_write

    return atomic_write(path, text)


# ---------------------------------------------------------------------------------------- live server
class MeshcatServer:
    """meshcat's ZMQ/websocket bridge running in a daemon thread of this process.

    Both ports are chosen free by the OS (meshcat's own default would scan up from 6000/7000 and move
    silently when those are taken); read the real addresses from ``zmq_url`` and ``web_url``.
    """

    def __init__(self, host: str = "127.0.0.1"):
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.bridge = None
        self._thread = threading.Thread(target=self._run, args=(host,), name="meshcat-server", daemon=True)
        self._thread.start()
        if not self._ready.wait(30):
            raise RuntimeError("the meshcat server did not start within 30 s")
        if self._error is not None:
            raise RuntimeError(f"the meshcat server could not start: {self._error}") from self._error
        self.zmq_url: str = self.bridge.zmq_url
        self.web_url: str = self.bridge.web_url

    def _run(self, host: str) -> None:
        import asyncio

        from meshcat.servers.zmqserver import ZMQWebSocketBridge

        asyncio.set_event_loop(asyncio.new_event_loop())
        try:
            for attempt in range(20):
                zmq_port, web_port = _free_port(host), _free_port(host)
                try:
                    self.bridge = ZMQWebSocketBridge(zmq_url=f"tcp://{host}:{zmq_port}", host=host, port=web_port)
                    break
                except OSError:  # lost a race for a port: pick others
                    if attempt == 19:
                        raise
        except BaseException as exc:
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        self.bridge.run()

    def stop(self) -> None:
        """Stop the server thread (the viewer pages lose their connection)."""
        if self.bridge is not None and self._thread.is_alive():
            loop = self.bridge.ioloop
            loop.add_callback(loop.stop)
            self._thread.join(5)
            self.bridge.zmq_socket.close(linger=0)


def _free_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def start_server(open: bool = False):
    """A ``meshcat.Visualizer`` connected to a new in-process server on free ports (prints the URL).

    The server object is ``viewer.window.server`` (``.stop()``, ``.web_url``).
    """
    import meshcat

    server = MeshcatServer()
    vis = meshcat.Visualizer(zmq_url=server.zmq_url)
    vis.window.server = server
    if open:
        vis.open()
    return vis


# ---------------------------------------------------------------------------------------- arms
@functools.lru_cache(maxsize=8)
def _load_cached(name: str):
    from flexarm.urdf import load

    return load(name)


def _arm_of(obj, plant=None):
    """RigidArm from an arm, a FlexibleJointArm, a robot name or a Result (+ optional plant)."""
    from flexarm.dynamics import RigidArm
    from flexarm.sim.result import Result

    if plant is not None:
        return _arm_of(plant)
    if isinstance(obj, RigidArm):
        return obj
    if isinstance(getattr(obj, "arm", None), RigidArm):
        return obj.arm
    if isinstance(obj, str):
        return _load_cached(obj)
    if isinstance(obj, Result):
        name = obj.meta.get("robot")
        if not name:
            raise ConfigError("this Result does not say which robot it ran (meta['robot']): pass plant=")
        try:
            arm = _load_cached(name)
        except Exception as exc:
            raise ConfigError(f"cannot rebuild robot {name!r} of this Result ({exc}); pass plant=") from None
        names = obj.meta.get("joint_names")
        if names is not None and list(names) != list(arm.joint_names):
            raise ConfigError(f"robot {name!r} has joints {list(arm.joint_names)} but the Result has {list(names)}; "
                              "pass plant=")
        return arm
    raise ConfigError(f"expected a RigidArm, FlexibleJointArm, robot name or Result, not {type(obj).__name__}")


def _ghost_visualizer_class():
    from pinocchio.visualize import MeshcatVisualizer

    class GhostVisualizer(MeshcatVisualizer):
        """Pinocchio's MeshcatVisualizer drawing every geometry in one translucent colour.

        Meshes are sent as plain triangles (from the geometry's BVH, or the mesh file): a Collada file's
        own materials would ignore the override, and binary triangles are much smaller than the DAE.
        """

        ghost_color = GHOST_COLOR
        ghost_alpha = 0.3

        def loadViewerGeometryObject(self, geometry_object, geometry_type, color=None):
            import meshcat.geometry as mg

            obj = None
            geom = geometry_object.geometry
            if _is_coal_shape(geom):
                obj = self.loadPrimitive(geometry_object)
            if obj is None:
                tri = _triangles(geometry_object)
                if tri is not None:
                    obj = mg.TriangularMeshGeometry(*tri)
            if obj is None:
                return super().loadViewerGeometryObject(geometry_object, geometry_type, color)
            # polygon offset: where the ghost coincides with the arm (good tracking) the arm wins the depth
            # test instead of z-fighting with it
            material = mg.MeshPhongMaterial(color=self.ghost_color, opacity=self.ghost_alpha, transparent=True,
                                            depthWrite=False, polygonOffset=True, polygonOffsetFactor=2.0,
                                            polygonOffsetUnits=2.0)
            self.viewer[self.getViewerNodeName(geometry_object, geometry_type)].set_object(obj, material)

    return GhostVisualizer


def _is_coal_shape(geom) -> bool:
    try:
        import coal
    except ImportError:  # pragma: no cover - pin wheels ship coal
        return False
    return isinstance(geom, coal.ShapeBase)


def _triangles(geometry_object):
    """(vertices (N, 3) float32, faces (M, 3) uint32) of a mesh geometry, in the unscaled mesh frame."""
    geom = geometry_object.geometry
    if not (hasattr(geom, "num_tris") and hasattr(geom, "tri_indices")):
        return None
    scale = np.asarray(geometry_object.meshScale, dtype=float)
    key = (geometry_object.meshPath, tuple(scale), int(geom.num_vertices), int(geom.num_tris))
    cached = _TRIANGLES.get(key)
    if cached is None:
        verts = np.asarray(geom.vertices(), dtype=float)
        faces = np.empty((geom.num_tris, 3), dtype=np.uint32)
        for k in range(geom.num_tris):
            t = geom.tri_indices(k)
            faces[k] = (t[0], t[1], t[2])
        # coal holds the mesh already scaled by meshScale; Pinocchio's placement scales again
        verts = verts / np.where(scale == 0, 1.0, scale)
        cached = (verts.astype(np.float32), faces)
        if len(_TRIANGLES) > 64:
            _TRIANGLES.clear()
        _TRIANGLES[key] = cached
    return cached


_TRIANGLES: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}


def _load_robot(arm, vis, root: str, ghost: bool = False, alpha: float = 0.3):
    from pinocchio.visualize import MeshcatVisualizer

    cls = _ghost_visualizer_class() if ghost else MeshcatVisualizer
    geometry = arm.visual_model
    if ghost:  # the ghost shows only what moves: parts fixed to the world would just overlap the arm's
        geometry = pin.GeometryModel()
        for g in arm.visual_model.geometryObjects:
            if g.parentJoint != 0:
                geometry.addGeometryObject(g)
    viz = cls(arm.model, None, geometry)
    if ghost:
        viz.ghost_alpha = float(alpha)
    viz.initViewer(viewer=vis)
    viz.loadViewerModel(rootNodeName=root)  # sets display_* (display() needs them)
    return viz


# ---------------------------------------------------------------------------------------- the view
class MeshcatView:
    """An arm in a meshcat scene (what :func:`show` and :func:`animate` return).

    Attributes: ``vis`` (the ``meshcat.Visualizer``), ``arm``, ``robot`` (Pinocchio's
    ``MeshcatVisualizer`` of the arm), ``ghost`` (of the desired configuration, or None), ``animation``
    (the ``meshcat.animation.Animation`` played, or None), ``info`` (what the page manifest reports).
    """

    def __init__(self, arm, vis, *, ghost: bool = False, ghost_alpha: float = 0.3):
        self.arm = arm
        self.vis = vis
        boxes = [g.name[: -len(PLACEHOLDER_SUFFIX)] for g in arm.visual_model.geometryObjects
                 if g.name.endswith(PLACEHOLDER_SUFFIX)]
        if boxes:
            warnings.warn(f"flexarm.viz: the mesh files of link(s) {boxes} of {arm.name!r} were not found "
                          "(loaded with check_meshes=False): each is drawn as its collision primitive or a box "
                          "with its mass and inertia",
                          UserWarning, stacklevel=3)
        for root in (ROBOT_ROOT, GHOST_ROOT, "paths", "rotors"):  # a reused viewer: drop an older scene
            vis[root].delete()
        self.robot = _load_robot(arm, vis, ROBOT_ROOT)
        self.ghost = _load_robot(arm, vis, GHOST_ROOT, ghost=True, alpha=ghost_alpha) if ghost else None
        self.animation = None
        self.legend: str | None = None
        self.info: dict = {"robot": arm.name, "nodes": [f"{ROBOT_ROOT}/visuals/{g.name}"
                                                        for g in arm.visual_model.geometryObjects],
                           "placeholder_links": boxes}
        if self.ghost is not None:
            self.info["ghost_nodes"] = [f"{GHOST_ROOT}/visuals/{g.name}"
                                        for g in self.ghost.visual_model.geometryObjects]
        self._sync_page()

    @property
    def recording(self) -> bool:
        """True when drawn into a :class:`RecordingWindow` (no server; the page is written from the record)."""
        return isinstance(self.vis.window, RecordingWindow)

    def display(self, q) -> None:
        """Put the arm at joint coordinates q (n,) (flexarm angles; continuous joints handled)."""
        self.robot.display(self.arm.config(q))

    def display_ghost(self, q) -> None:
        """Put the ghost (the desired configuration) at joint coordinates q (n,)."""
        if self.ghost is None:
            raise ConfigError("this view has no ghost (animate() makes one)")
        self.ghost.display(self.arm.config(q))

    def url(self) -> str | None:
        """The live viewer's URL (None for a recording view)."""
        return self.vis.window.web_url

    def open(self):
        """Open the live viewer in a browser tab; returns the view."""
        self.vis.open()
        return self

    def static_html(self) -> str:
        """The scene as one self-contained page (from the recording, or from the live server)."""
        self._sync_page()
        return self.vis.static_html()

    def _repr_html_(self) -> str:
        """The notebook display: a recording view's page in an ``<iframe srcdoc>`` (escaped; saved with the
        notebook's outputs), a live view's server page in an ``<iframe src>`` (see :mod:`flexarm.viz.notebook`)."""
        from flexarm.viz.notebook import iframe_html

        title = f"flexarm - {self.arm.name}"
        if self.recording:
            return iframe_html(self.static_html(), title=title)
        return iframe_html(src=self.url(), title=title)

    def save_html(self, path: str | os.PathLike, **page) -> Path:
        """Write :meth:`static_html` to ``path`` atomically. Page options (recording views): ``controls``,
        ``compress``, ``legend`` (False to drop the legend), ``title``."""
        if page:
            if not self.recording:
                raise ConfigError("page options need a recording view (save_html(result, path) makes one)")
            self.vis.window.page.update(self._page_options(**page))
        return write_atomic(path, self.static_html())

    # -- scene settings
    def set_background(self, top, bottom=None) -> None:
        """Background gradient colours (RGB in [0, 1]); one colour gives a solid background."""
        top = _rgb(top)
        bottom = top if bottom is None else _rgb(bottom)
        self.vis["/Background"].set_property("top_color", top)
        self.vis["/Background"].set_property("bottom_color", bottom)

    def set_grid(self, visible: bool) -> None:
        """Show or hide meshcat's ground grid."""
        self.vis["/Grid"].set_property("visible", bool(visible))

    def set_axes(self, visible: bool) -> None:
        """Show or hide meshcat's world axes."""
        self.vis["/Axes"].set_property("visible", bool(visible))

    def set_camera(self, target, position) -> None:
        """Look from ``position`` at ``target`` (world frame [m]), through meshcat's property paths.

        Pinocchio 4.1's setCameraPosition/setCameraTarget call meshcat methods that 0.3.2 lacks, and
        meshcat 0.3.2's orbit controls always look at the world origin; so the camera is placed at
        ``position - target`` and the scene (``/meshcat``, ``/Grid``, ``/Axes``) is shifted by
        ``-target`` (node transforms under ``/meshcat`` are unchanged).
        """
        target = np.asarray(target, dtype=float)
        position = np.asarray(position, dtype=float)
        if target.shape != (3,) or position.shape != (3,) or not np.all(np.isfinite([*target, *position])):
            raise ConfigError(f"camera target and position must be 3 finite numbers, got {target}, {position}")
        offset = position - target
        if np.linalg.norm(offset) < 1e-9:
            raise ConfigError("camera position and target coincide")
        shift = np.eye(4)
        shift[:3, 3] = -target
        for node in ("/meshcat", "/Grid", "/Axes"):
            self.vis[node].set_transform(shift)
        self.vis["/Cameras/default"].set_transform(np.eye(4))
        # the camera lives in a Y-up frame rotated +90 deg about x: world (x, y, z) -> (x, z, -y)
        self.vis["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])])
        self.info["camera"] = {"target": target.tolist(), "position": position.tolist()}

    def frame_camera(self, points) -> None:
        """Point the camera at a cloud of points (N, 3) so that all of them are in view."""
        pts = np.asarray(points, dtype=float).reshape(-1, 3)
        lo, hi = pts.min(axis=0), pts.max(axis=0)
        centre = 0.5 * (lo + hi)
        extent = float(np.linalg.norm(hi - lo))
        radius = max(0.5 * extent + 0.08 * extent, 0.15)  # the points are joint origins: leave room for links
        direction = np.array([1.0, 0.75, 0.6])
        direction /= np.linalg.norm(direction)
        distance = 1.1 * radius / np.sin(np.radians(75.0) / 2)  # bounding sphere in meshcat's 75 deg field
        self.set_camera(centre, centre + distance * direction)

    # -- page
    def _page_options(self, *, controls: bool | None = None, compress: bool | None = None, legend=None,
                      title: str | None = None) -> dict:
        opts = {}
        if controls is not None:
            opts["controls"] = bool(controls)
        if compress is not None:
            opts["compress"] = bool(compress)
        if legend is not None:
            opts["legend"] = self.legend if legend is True else (legend or None)
        if title is not None:
            opts["title"] = title
        return opts

    def _sync_page(self) -> None:
        if self.recording:
            page = self.vis.window.page
            page["manifest"] = self.info
            page.setdefault("title", f"flexarm - {self.arm.name}")
            if self.legend is not None:
                page.setdefault("legend", self.legend)


def _rgb(color) -> list[float]:
    if isinstance(color, int):
        return [((color >> 16) & 255) / 255, ((color >> 8) & 255) / 255, (color & 255) / 255]
    c = [float(x) for x in color]
    if len(c) != 3 or not all(0.0 <= x <= 1.0 for x in c):
        raise ConfigError(f"a colour is 3 numbers in [0, 1] or a 0xRRGGBB int, got {color!r}")
    return c


def _setup(view: MeshcatView, *, background=None, grid: bool | None = None, axes: bool | None = None,
           camera=None) -> None:
    if background is not None:
        if not isinstance(background, int) and np.ndim(background) == 2:  # (top, bottom)
            view.set_background(*background)
        else:
            view.set_background(background)
    if grid is not None:
        view.set_grid(grid)
    if axes is not None:
        view.set_axes(axes)
    if camera is not None and camera is not False:
        target, position = camera
        view.set_camera(target, position)


_DEFAULT: list = []


def default_viewer(open: bool = False):
    """The session's live viewer: started on first use (in-process server, URL printed), then reused,
    so repeated show()/animate() calls update the same browser tab."""
    if not _DEFAULT or not _DEFAULT[0].window.server._thread.is_alive():
        _DEFAULT[:] = [start_server()]
    if open:
        _DEFAULT[0].open()
    return _DEFAULT[0]


def _viewer_for(viewer, open: bool):
    if viewer is None:
        from flexarm.viz.notebook import in_notebook

        if in_notebook() and not open:  # in a Jupyter cell: the returned view displays inline (no server)
            return recording_viewer()
        return default_viewer(open=open)
    vis = viewer.vis if isinstance(viewer, MeshcatView) else viewer
    if open:
        vis.open()
    return vis


def show(arm_or_result, q=None, *, viewer=None, open: bool = False, plant=None, background=None,
         grid: bool | None = None, axes: bool | None = None, camera=None) -> MeshcatView:
    """Display an arm at q (default: its neutral configuration; a Result's last link position).

    Parameters
    ----------
    arm_or_result : RigidArm, FlexibleJointArm, robot name or Result
        What to show (a Result's arm is rebuilt from ``meta["robot"]`` unless ``plant`` is given).
    q : array_like (n,), optional
        Joint coordinates (flexarm angles, not Pinocchio's cos/sin form).
    viewer : meshcat.Visualizer or MeshcatView, optional
        Where to draw. Default: the session's live viewer (:func:`default_viewer`: an in-process meshcat
        server on free ports, started once, its URL printed; ``open=True`` opens a browser tab); in a
        Jupyter kernel (unless ``open=True``) a recording viewer, so that the returned view shows in the
        cell (:mod:`flexarm.viz.notebook`). The
        MeshcatView of the same arm only moves the arm. :func:`recording_viewer` gives a server-less one
        whose page :meth:`MeshcatView.save_html` writes.
    open : bool
        Open the live viewer in a browser tab.
    plant : FlexibleJointArm or RigidArm, optional
        The arm of a Result (default: rebuilt from ``meta["robot"]``).
    background, grid, axes, camera :
        Scene settings: background colour (RGB in [0, 1] or 0xRRGGBB; a (top, bottom) pair for a
        gradient), grid/axes visibility (None: meshcat's default), ``(target, position)`` of the camera
        (default: framed on the arm; False: meshcat's default camera).

    Returns
    -------
    MeshcatView
    """
    from flexarm.sim.result import Result

    arm = _arm_of(arm_or_result, plant)
    if q is None:
        q = arm_or_result.q1[-1] if isinstance(arm_or_result, Result) else arm.neutral()
    q = arm.check(q, "q")
    if isinstance(viewer, MeshcatView) and viewer.arm.model is arm.model:
        view = viewer
    else:
        view = MeshcatView(arm, _viewer_for(viewer, open))
        if camera is None:
            view.frame_camera(_joint_origins(arm, [q]))
    _setup(view, background=background, grid=grid, axes=axes, camera=camera)
    view.display(q)
    view.info["q"] = q.tolist()
    view._sync_page()
    return view


def _joint_origins(arm, qs) -> np.ndarray:
    model, data = arm.model, arm.model.createData()
    pts = []
    for q in qs:
        pin.forwardKinematics(model, data, arm.config(q))
        pin.updateFramePlacements(model, data)
        pts.extend(data.oMi[j].translation.copy() for j in range(model.njoints))
        pts.append(data.oMf[arm.model.getFrameId(arm.ee_frame)].translation.copy())
    return np.array(pts)


# ---------------------------------------------------------------------------------------- animation
def _frame_indices(t: np.ndarray, fps: float, speed: float) -> np.ndarray:
    if len(t) < 2:
        return np.arange(len(t))
    dt = float(np.median(np.diff(t)))
    step = max(1, round(speed / (fps * dt))) if dt > 0 else 1
    idx = np.arange(0, len(t), step)
    if idx[-1] != len(t) - 1:
        idx = np.append(idx, len(t) - 1)
    return idx


def _decimate(points, limit: int = MAX_PATH_POINTS) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if len(pts) > limit:
        keep = np.unique(np.append(np.linspace(0, len(pts) - 1, limit).astype(int), len(pts) - 1))
        pts = pts[keep]
    return pts


def _joint_axis(model, data, j: int) -> tuple[np.ndarray, bool]:
    """(unit axis in the joint frame, is_prismatic) of 1-DOF joint j (data after forwardKinematics)."""
    S = np.asarray(data.joints[j].S, dtype=float).reshape(6, -1)[:, 0]
    lin, ang = S[:3], S[3:]
    if np.linalg.norm(ang) > 1e-9:
        return ang / np.linalg.norm(ang), False
    return lin / np.linalg.norm(lin), True


def _needle_frame(axis: np.ndarray) -> np.ndarray:
    """Rotation whose y column is the joint axis (three.js cylinders are y-aligned), x the needle."""
    e = np.eye(3)[0] if abs(axis[0]) < 0.9 else np.eye(3)[1]
    x = e - axis * (e @ axis)
    x /= np.linalg.norm(x)
    return np.column_stack([x, axis, np.cross(x, axis)])


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    return pin.AngleAxis(float(angle), axis).toRotationMatrix()


class _Rotors:
    """The deflection markers: a disc with a link needle and a motor needle at every joint."""

    def __init__(self, arm, vis, q1, q2, radius: float):
        import meshcat.geometry as mg

        self.arm, self.vis = arm, vis
        model = arm.model
        self.data = model.createData()
        pin.forwardKinematics(model, self.data, arm.config(q1[0]))
        self.joints = []
        deflection = np.abs(np.asarray(q2) - np.asarray(q1))
        for j in range(1, model.njoints):
            axis, prismatic = _joint_axis(model, self.data, j)
            i = model.idx_vs[j]
            self.joints.append((j, i, model.names[j], axis, prismatic, _needle_frame(axis)))
        rev = [i for (_, i, _, _, p, _) in self.joints if not p]
        pri = [i for (_, i, _, _, p, _) in self.joints if p]
        big = float(deflection[:, rev].max()) if rev and deflection.size else 0.0
        self.gain = float(np.clip(DEFLECTION_SHOWN / big, 1.0, 1e4)) if big > 0 else 1.0
        big_p = float(deflection[:, pri].max()) if pri and deflection.size else 0.0
        self.gain_prismatic = float(np.clip(radius / big_p, 1.0, 1e4)) if big_p > 0 else 1.0
        r = radius

        def mat(color, opacity=0.95):
            return mg.MeshLambertMaterial(color=color, opacity=opacity, transparent=True, depthTest=False)

        for (_, _, name, _, _, _) in self.joints:
            base = vis[f"rotors/{name}"]
            base["stator/disc"].set_object(mg.Cylinder(0.15 * r, r), mat(DISC_COLOR, 0.6))
            base["stator/needle"].set_object(mg.Box([0.95 * r, 0.2 * r, 0.12 * r]), mat(LINK_NEEDLE_COLOR))
            base["rotor/needle"].set_object(mg.Box([1.1 * r, 0.14 * r, 0.2 * r]), mat(ROTOR_COLOR))
            for part, lift in (("stator/needle", 0.14), ("rotor/needle", 0.3)):
                T = np.eye(4)
                T[:3, 3] = [0.5 * r if part == "stator/needle" else 0.55 * r, lift * r, 0.0]
                base[part].set_transform(T)

    def poses(self, q1, q2):
        """{path: 4x4} of the stator and rotor groups at one sample."""
        model, data = self.arm.model, self.data
        pin.forwardKinematics(model, data, self.arm.config(q1))
        out = {}
        for (j, i, name, axis, prismatic, A) in self.joints:
            M = data.oMi[j]
            stator = np.eye(4)
            stator[:3, :3] = M.rotation @ A
            stator[:3, 3] = M.translation
            rotor = stator.copy()
            d = float(q2[i] - q1[i])
            if prismatic:
                rotor[:3, 3] = M.translation + M.rotation @ axis * (self.gain_prismatic * d)
            else:
                rotor[:3, :3] = M.rotation @ _rot(axis, self.gain * d) @ A
            out[f"rotors/{name}/stator"] = stator
            out[f"rotors/{name}/rotor"] = rotor
        return out


def _geometry_poses(viz, q_pin) -> dict[str, np.ndarray]:
    """{node path (under the viewer root): 4x4 unscaled placement oMg} for one configuration."""
    pin.forwardKinematics(viz.model, viz.data, q_pin)
    pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
    return {viz.getViewerNodeName(g, pin.GeometryType.VISUAL): viz.visual_data.oMg[k].homogeneous
            for k, g in enumerate(viz.visual_model.geometryObjects) if g.parentJoint != 0}  # the rest stays put


def animate(result, *, plant=None, viewer=None, speed: float = 1.0, fps: float = 50.0, ghost: bool = True,
            ghost_alpha: float = 0.3, paths: bool = True, rotors: bool = True, rotor_size: float | None = None,
            play: bool = True, repetitions: int = 1, open: bool = False, background=None,
            grid: bool | None = None, axes: bool | None = None, camera=None) -> MeshcatView:
    """Play a Result at real speed in a meshcat scene (see the module docstring for what is drawn).

    Parameters
    ----------
    result : Result
    plant : FlexibleJointArm or RigidArm, optional
        The arm that ran; default ``flexarm.load(result.meta["robot"])``.
    viewer : meshcat.Visualizer or MeshcatView, optional
        Default: the session's live viewer (:func:`default_viewer`); in a Jupyter kernel a recording one, so
        that the returned view plays in the cell. :func:`save_html` passes a recording one.
    speed : float
        Playback rate (1 = real time, 0.5 = slow motion).
    fps : float
        Keyframes per second of playback (samples are decimated to this, 30-60 is smooth).
    ghost, ghost_alpha, paths, rotors, rotor_size :
        What to draw: the translucent desired configuration, the end-effector paths, the deflection
        markers (disc radius [m], default 5 % of the arm's extent).
    play, repetitions :
        Start playing at once; how many times (meshcat's options).
    open : bool
        Open the live viewer in a browser tab.
    background, grid, axes, camera :
        As in :func:`show`; the camera is framed on the whole motion by default.
    """
    import meshcat.animation
    import meshcat.geometry as mg

    if not (np.isfinite(speed) and speed > 0):
        raise ConfigError(f"speed must be finite and > 0, got {speed}")
    if not (np.isfinite(fps) and fps > 0):
        raise ConfigError(f"fps must be finite and > 0, got {fps}")
    t = np.asarray(result.t, dtype=float)
    if len(t) == 0:
        raise ConfigError("the Result has no samples to animate")
    arm = _arm_of(result, plant)
    q1, q2 = np.asarray(result.q1, dtype=float), np.asarray(result.q2, dtype=float)
    if q1.shape[1] != arm.n:
        raise ConfigError(f"the Result has {q1.shape[1]} joints, the arm {arm.name!r} has {arm.n}")
    qd = np.asarray(result.ref["q"], dtype=float) if "q" in result.ref else None
    ghost = ghost and qd is not None and qd.shape == q1.shape
    # a diverged run's partial Result: show it up to its last finite state
    bad = ~np.all(np.isfinite(np.hstack([q1, q2] + ([qd] if ghost else []))), axis=1)
    count = int(np.argmax(bad)) if bad.any() else len(t)
    if count == 0:
        raise ConfigError("the Result has no finite state to animate")
    t, q1, q2 = t[:count], q1[:count], q2[:count]
    qd = qd[:count] if ghost else None
    ee = None if result.ee is None else np.asarray(result.ee, dtype=float)[:count]
    ee_ref = None if result.ee_ref is None else np.asarray(result.ee_ref, dtype=float)[:count]

    vis = _viewer_for(viewer, open)
    view = MeshcatView(arm, vis, ghost=ghost, ghost_alpha=ghost_alpha)
    idx = _frame_indices(t, fps, speed)

    # extent of the motion: camera and marker size
    sample = idx[:: max(1, len(idx) // 12)]
    cloud = [_joint_origins(arm, q1[sample])]
    for series in (ee, ee_ref):
        if series is not None and len(series):
            cloud.append(series[np.all(np.isfinite(series), axis=1)])
    cloud = np.vstack(cloud)
    extent = max(float(np.linalg.norm(cloud.max(axis=0) - cloud.min(axis=0))), 0.1)

    drawn = []
    for name, series, color in (("desired", ee_ref, DESIRED_COLOR), ("actual", ee, ACTUAL_COLOR)):
        if paths and series is not None and len(series) > 1 and np.all(np.isfinite(series)):
            pts = _decimate(series).T.astype(np.float32)
            vis[f"paths/{name}"].set_object(mg.Line(mg.PointsGeometry(pts),
                                                    mg.LineBasicMaterial(color=color, linewidth=2)))
            drawn.append(name)
    markers = _Rotors(arm, vis, q1, q2, rotor_size or 0.05 * extent) if rotors else None

    # the first frame as static transforms (also sets any mesh scale, which the keyframes leave alone)
    view.display(q1[0])
    if view.ghost is not None:
        view.display_ghost(qd[0])
    if markers is not None:
        for path, T in markers.poses(q1[0], q2[0]).items():
            vis[path].set_transform(T)

    anim = meshcat.animation.Animation(default_framerate=fps)
    t0 = t[0]
    for k in idx:
        frame = float((t[k] - t0) / speed * fps)
        poses = _geometry_poses(view.robot, arm.config(q1[k]))
        if view.ghost is not None:
            poses.update(_geometry_poses(view.ghost, arm.config(qd[k])))
        if markers is not None:
            poses.update(markers.poses(q1[k], q2[k]))
        with anim.at_frame(vis, frame) as f:
            for path, T in poses.items():
                f[path].set_transform(T)
    vis.set_animation(anim, play=play, repetitions=repetitions)
    view.animation = anim

    if camera is None:
        view.frame_camera(cloud)
    _setup(view, background=background, grid=grid, axes=axes, camera=camera)
    duration = float((t[idx[-1]] - t0) / speed)
    view.info.update({
        "duration": duration, "simulated_time": float(t[-1] - t0), "speed": float(speed), "fps": float(fps),
        "frames": len(idx), "samples": len(t), "samples_dropped": len(result.t) - len(t),
        "joint_names": list(arm.joint_names),
        "deflection_gain": markers.gain if markers else None,
        "max_deflection_deg": np.degrees(np.abs(q1 - q2).max(axis=0)).tolist(),
        "paths": drawn,
        "plant": result.meta.get("plant"), "controller": result.meta.get("controller"),
    })
    view.legend = _legend(view, markers)
    view._sync_page()
    return view


def _legend(view: MeshcatView, markers) -> str:
    info = view.info
    rows = [f"<strong>{html.escape(str(info.get('plant') or view.arm.name))}</strong>"
            + (f" &middot; {html.escape(str(info['controller']))}" if info.get("controller") else "")
            + f" &middot; {info['simulated_time']:.3g} s"]
    if view.ghost is not None:
        rows.append(f'<b style="background:#{GHOST_COLOR:06x};opacity:.6"></b> ghost: desired configuration')
    if "desired" in info["paths"]:
        rows.append(f'<b style="background:#{DESIRED_COLOR:06x}"></b> desired end-effector path')
    if "actual" in info["paths"]:
        rows.append(f'<b style="background:#{ACTUAL_COLOR:06x}"></b> actual end-effector path')
    if markers is not None:
        rows.append(f'<b style="background:#{ROTOR_COLOR:06x}"></b> motor needle vs '
                    f'<b style="background:#{LINK_NEEDLE_COLOR:06x}"></b> link needle: '
                    f"deflection q2 - q1 &times; {markers.gain:.3g}")
    return "<br>".join(rows)


def save_html(result, path: str | os.PathLike, *, controls: bool = True, compress: bool = True,
              legend: bool = True, title: str | None = None, **kw) -> Path:
    """Write the :func:`animate` scene of a Result as one self-contained HTML file (atomically).

    Works offline from ``file://``: the page holds meshcat's viewer (three.js) and every mesh.
    ``kw`` goes to :func:`animate` (``plant``, ``speed``, ``fps``, ``ghost``, ``background``, ...);
    ``controls=False`` hides meshcat's control panel, ``legend=False`` the legend, ``compress=False``
    stores the scene commands uncompressed (larger; for browsers without ``DecompressionStream``).
    Returns the path written.
    """
    if "viewer" in kw:
        raise ConfigError("save_html records its own scene; use animate(viewer=...) for a live viewer")
    view = animate(result, viewer=recording_viewer(), **kw)
    page = {"controls": controls, "compress": compress, "legend": view.legend if legend else None}
    if title is not None:
        page["title"] = title
    view.vis.window.page.update(page)
    return write_atomic(path, view.static_html())
