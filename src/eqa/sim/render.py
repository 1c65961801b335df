"""Headless OpenGL renderer: RGB, depth (m) and semantic ids in one draw per frame.

moderngl on EGL: Mesa's llvmpipe on a CPU machine, the NVIDIA driver where a GPU is present.
A house is uploaded once as one vertex buffer; each frame is a single draw into a framebuffer
with three colour attachments:

- 0: RGBA8 colour, lit by an ambient and a directional term per face;
- 1: R32F eye-space depth in metres (distance along the view axis, as depth cameras report);
- 2: R32I packed ids, ``instance << 16 | category << 8 | room`` (see :mod:`eqa.house.mesh`).

Images are returned top row first, as numpy arrays that own their memory.
"""

from __future__ import annotations

import math
import os
import threading
import weakref
from dataclasses import dataclass

import numpy as np

from eqa.house.mesh import Mesh, lit_colors
from eqa.params import AGENT
from eqa.sim.agent import N_HEADINGS

NEAR, FAR = 0.05, 60.0
SKY_RGB = (178, 205, 235)  # what is seen beyond a balcony railing
TILE = 1.5  # side of the floor-plan tiles used for frustum culling (m)

# Lighting is static (a fixed sun plus ambient), so it is baked into the vertex colours at load
# time and the vertex shader is one matrix product: llvmpipe shades vertices on the calling
# thread, so this is the renderer's hot loop. For a perspective projection clip w equals the
# eye-space depth, which is what the depth attachment stores.
_VERTEX = """
#version 330
uniform mat4 mvp;
in vec3 in_pos;
in vec3 in_color;
in int in_ids;
out vec3 v_color;
out float v_depth;
flat out int v_ids;
void main() {
    gl_Position = mvp * vec4(in_pos, 1.0);
    v_depth = gl_Position.w;
    v_color = in_color;
    v_ids = in_ids;
}
"""

_FRAGMENT = """
#version 330
in vec3 v_color;
in float v_depth;
flat in int v_ids;
layout(location = 0) out vec4 out_color;
layout(location = 1) out float out_depth;
layout(location = 2) out int out_ids;
void main() {
    out_color = vec4(v_color, 1.0);
    out_depth = v_depth;
    out_ids = v_ids;
}
"""


_bound = threading.local()  # .ctx: weak reference to the context last made current here


def _make_current(ctx) -> None:
    """Make ``ctx`` the current GL context (EGL binds one per thread) unless it already is.

    Every Renderer method that touches GL calls this first, so that several renderers (or envs)
    in one process each draw into and read from their own framebuffer.
    """
    bound = getattr(_bound, "ctx", None)
    if bound is None or bound() is not ctx:
        ctx.__enter__()
        _bound.ctx = weakref.ref(ctx)


class RendererUnavailable(RuntimeError):
    """No usable headless OpenGL (EGL) on this machine."""


def create_context():
    """A standalone OpenGL 3.3 context on EGL, or a clear error saying what to install."""
    try:
        import moderngl
    except ImportError as e:  # pragma: no cover - moderngl is a dependency
        raise RendererUnavailable(
            f"moderngl is not installed ({e}); run `pip install moderngl` or `make demo`"
        ) from None
    # llvmpipe hands each frame to rasteriser threads and waits for them; for frames this
    # small the hand-off costs more than it saves (measured: 2.6k vs 1.6k FPS at 128 px), and
    # rendering inline leaves the other cores to other environments. Set LP_NUM_THREADS
    # yourself to override; it only matters to Mesa's software rasteriser.
    os.environ.setdefault("LP_NUM_THREADS", "0")
    try:
        return moderngl.create_context(standalone=True, backend="egl", require=430)
    except Exception as e:
        raise RendererUnavailable(
            f"could not create a headless OpenGL context through EGL ({e}). "
            "Install EGL and Mesa's software rasteriser (Debian/Ubuntu: "
            "`apt-get install libegl1 libgl1-mesa-dri libegl-mesa0`), or the NVIDIA driver "
            "on a GPU machine."
        ) from None


def look_at(eye: np.ndarray, yaw: float, pitch: float = 0.0) -> np.ndarray:
    """World-to-camera matrix for a camera at ``eye`` facing heading ``yaw`` (radians, z up).

    Camera axes: right s = (sin yaw, -cos yaw, 0), forward f, up u = s x f; OpenGL looks down -z.
    Written out by hand: this runs every frame and numpy's small-array calls are slow.
    """
    cy, sy, cp, sp = math.cos(yaw), math.sin(yaw), math.cos(pitch), math.sin(pitch)
    f = (cy * cp, sy * cp, sp)
    s = (sy, -cy, 0.0)
    u = (s[1] * f[2] - s[2] * f[1], s[2] * f[0] - s[0] * f[2], s[0] * f[1] - s[1] * f[0])
    ex, ey, ez = float(eye[0]), float(eye[1]), float(eye[2])
    return np.array(
        [
            [s[0], s[1], s[2], -(s[0] * ex + s[1] * ey + s[2] * ez)],
            [u[0], u[1], u[2], -(u[0] * ex + u[1] * ey + u[2] * ez)],
            [-f[0], -f[1], -f[2], f[0] * ex + f[1] * ey + f[2] * ez],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def perspective(vfov_deg: float, aspect: float, near: float = NEAR, far: float = FAR):
    """OpenGL projection matrix."""
    t = 1.0 / np.tan(np.radians(vfov_deg) / 2)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2] = (far + near) / (near - far)
    m[2, 3] = 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


@dataclass
class Frame:
    """One egocentric observation."""

    rgb: np.ndarray  # (H, W, 3) uint8
    depth: np.ndarray  # (H, W) float32, metres; FAR where nothing is hit
    instance: np.ndarray  # (H, W) int32: object id + 1, 0 for structure / nothing
    category: np.ndarray  # (H, W) int32: eqa.house.catalog.SEMANTIC_ID
    room: np.ndarray  # (H, W) int32: room id + 1, 0 outside


def pack_ids(mesh: Mesh) -> np.ndarray:
    """Per-vertex ``instance << 16 | category << 8 | room`` (int32)."""
    if mesh.instance.max(initial=0) >= 1 << 15 or mesh.category.max(initial=0) >= 256:
        raise ValueError("too many objects or categories to pack into 32-bit ids")
    if mesh.room.max(initial=0) >= 256:
        raise ValueError("too many rooms to pack into 32-bit ids")
    return (mesh.instance << 16 | mesh.category << 8 | mesh.room).astype(np.int32)


class Renderer:
    """Renders one house at a fixed image size; reuse it for every frame of that house.

    Args:
        width, height: image size in pixels.
        vfov_deg: vertical field of view.
        ctx: an existing moderngl context to share (one is created on EGL otherwise).
    """

    def __init__(
        self,
        width: int = 224,
        height: int | None = None,
        vfov_deg: float = AGENT.vfov_deg,
        ctx=None,
    ):
        """Create the GL context, shaders and framebuffer."""
        self.width, self.height = int(width), int(height or width)
        if self.width < 1 or self.height < 1:
            raise ValueError(f"image size must be positive, got {self.width}x{self.height}")
        self.vfov_deg = vfov_deg
        self._own_ctx = ctx is None
        self.ctx = ctx or create_context()
        _make_current(self.ctx)
        # OpenGL's first pixel row is the bottom one. Flipping y in the projection renders the
        # image upside down, so rows read back top first and arrays need no copy; the flip
        # mirrors the winding too, hence clockwise front faces below.
        self.proj = np.diag([1.0, -1.0, 1.0, 1.0]) @ perspective(vfov_deg, self.width / self.height)
        self.prog = self.ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
        size = (self.width, self.height)
        self._color = self.ctx.renderbuffer(size, components=4)
        self._depth_m = self.ctx.renderbuffer(size, components=1, dtype="f4")
        self._ids = self.ctx.renderbuffer(size, components=1, dtype="i4")
        self._zbuf = self.ctx.depth_renderbuffer(size)
        self.fbo = self.ctx.framebuffer([self._color, self._depth_m, self._ids], self._zbuf)
        self.vao = None
        self.vbo = None
        self._indirect = None
        self.n_vertices = 0
        self._released = False

    def load(self, mesh: Mesh) -> None:
        """Upload ``mesh`` as the one vertex buffer drawn from now on.

        Triangles are sorted into square tiles of the floor plan so that each frame can skip
        the tiles outside the view frustum; the visible tiles, nearest first, go to the GPU as
        one indirect multi-draw (``glMultiDrawArraysIndirect``): still one draw call per frame.
        """
        _make_current(self.ctx)
        if self.vbo is not None:
            self.vao.release()
            self.vbo.release()
            self._indirect.release()
        n_tri = mesh.n_triangles
        tri = mesh.positions.reshape(n_tri, 3, 3)
        centre = tri.mean(axis=1)
        key = np.floor(centre[:, :2] / TILE).astype(np.int64)
        key = (key[:, 0] - key[:, 0].min()) * 100_000 + (key[:, 1] - key[:, 1].min())
        order = np.argsort(key, kind="stable")
        key = key[order]
        vert = (order[:, None] * 3 + np.arange(3)).ravel()
        data = np.empty(3 * n_tri, dtype=[("p", "f4", 3), ("c", "u1", 4), ("i", "i4")])
        data["p"] = mesh.positions[vert]
        data["c"][:, :3], data["c"][:, 3] = lit_colors(mesh)[vert], 255
        data["i"] = pack_ids(mesh)[vert]
        starts = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
        ends = np.r_[starts[1:], n_tri]
        pts = tri[order]
        self._tile_first = (3 * starts).astype(np.uint32)
        self._tile_end = (3 * ends).astype(np.uint32)
        lo = np.array([pts[a:b].reshape(-1, 3).min(0) for a, b in zip(starts, ends, strict=True)])
        hi = np.array([pts[a:b].reshape(-1, 3).max(0) for a, b in zip(starts, ends, strict=True)])
        self._tile_centre = 0.5 * (lo + hi)
        pick = np.array([[i >> k & 1 for k in range(3)] for i in range(8)])  # (8, 3) corner bits
        corners = np.where(pick[None], hi[:, None], lo[:, None])  # (K, 8, 3)
        self._tile_corners = np.concatenate(
            [corners.reshape(-1, 3), np.ones((corners.size // 3, 1))], axis=1
        ).astype(np.float32)  # (K * 8, 4) homogeneous
        self.vbo = self.ctx.buffer(data.tobytes())
        self.vao = self.ctx.vertex_array(
            self.prog, [(self.vbo, "3f 4f1 i", "in_pos", "in_color", "in_ids")]
        )
        self._indirect = self.ctx.buffer(reserve=20 * len(starts))
        self.n_vertices = 3 * n_tri

    def visible_tiles(self, mvp: np.ndarray) -> np.ndarray:
        """Boolean mask of tiles whose box is not entirely outside the frustum of ``mvp``."""
        clip = (self._tile_corners @ mvp.T.astype(np.float32)).reshape(-1, 8, 4)  # (K, 8, xyzw)
        x, y, z, w = clip[..., 0], clip[..., 1], clip[..., 2], clip[..., 3]
        outside = (
            (x < -w).all(1) | (x > w).all(1) | (y < -w).all(1) | (y > w).all(1) | (z < -w).all(1)
        )
        return ~outside

    def _draw(self, x: float, y: float, yaw: float, height: float, pitch: float) -> None:
        if self.vao is None:
            raise RuntimeError("no house loaded: call Renderer.load(house_mesh(house)) first")
        mvp = self.proj @ look_at(np.array([x, y, height]), yaw, pitch)
        self.prog["mvp"].write(mvp.T.astype("f4").tobytes())
        # Visible tiles, nearest first: early depth rejection then skips most hidden fragments.
        vis = np.flatnonzero(self.visible_tiles(mvp))
        d2 = (self._tile_centre[vis, 0] - x) ** 2 + (self._tile_centre[vis, 1] - y) ** 2
        vis = vis[np.argsort(d2)]
        # count, instances, first, base instance, pad: moderngl strides commands by 20 bytes.
        cmds = np.zeros((len(vis), 5), dtype=np.uint32)
        cmds[:, 0] = self._tile_end[vis] - self._tile_first[vis]
        cmds[:, 1] = 1
        cmds[:, 2] = self._tile_first[vis]
        self._indirect.write(cmds.tobytes())
        self.fbo.use()
        # Meshes are closed with consistent winding (a test checks it), so back faces can go.
        self.ctx.enable(self.ctx.DEPTH_TEST | self.ctx.CULL_FACE)
        self.ctx.front_face = "cw"
        # Each attachment gets its own clear value: sky colour, FAR metres, id 0.
        on, off = (True,) * 4, (False,) * 4
        self.fbo.color_mask = (on, off, off)
        self.fbo.clear(*(c / 255 for c in SKY_RGB), 1.0, depth=1.0)
        self.fbo.color_mask = (off, on, off)
        self.fbo.clear(FAR, 0.0, 0.0, 0.0)
        self.fbo.color_mask = (off, off, on)
        self.fbo.clear(0.0, 0.0, 0.0, 0.0)
        self.fbo.color_mask = (on, on, on)
        if len(cmds):
            self.vao.render_indirect(self._indirect, count=len(cmds))

    def render(
        self,
        x: float,
        y: float,
        yaw: float,
        height: float = AGENT.camera_height,
        pitch: float = 0.0,
        depth: bool = True,
        semantic: bool = True,
    ) -> Frame:
        """Render from camera position (x, y, height) looking along heading ``yaw`` (radians)."""
        _make_current(self.ctx)
        self._draw(x, y, yaw, height, pitch)
        h, w = self.height, self.width
        rgb = self._read(3, 0, "f1", np.uint8).reshape(h, w, 3)
        d = self._read(1, 1, "f4", np.float32).reshape(h, w) if depth else None
        if semantic:
            ids = self._read(1, 2, "i4", np.int32).reshape(h, w)
            inst, cat, room = ids >> 16, (ids >> 8) & 255, ids & 255
        else:
            inst = cat = room = None
        return Frame(rgb, d, inst, cat, room)

    def _read(self, components: int, attachment: int, dtype: str, np_dtype) -> np.ndarray:
        """Read one attachment into a fresh, writable array (no copy after the read)."""
        out = bytearray(self.width * self.height * components * np.dtype(np_dtype).itemsize)
        self.fbo.read_into(out, components=components, attachment=attachment, dtype=dtype)
        return np.frombuffer(out, np_dtype)

    def release(self) -> None:
        """Free GL objects and, if this renderer created it, the context."""
        if self._released:
            return
        _make_current(self.ctx)
        for obj in (
            self.vao,
            self.vbo,
            self._indirect,
            self.fbo,
            self._color,
            self._depth_m,
            self._ids,
            self._zbuf,
        ):
            if obj is not None:
                obj.release()
        self.prog.release()
        if self._own_ctx:
            self.ctx.release()
            _bound.ctx = None  # nothing is current any more; the next user binds its own
        self._released = True

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc) -> None:
        self.release()


def render_poses(
    renderer: Renderer, poses: list, semantic: bool = False, depth: bool = True
) -> list[Frame]:
    """The frames from poses [x, y, heading] in the house ``renderer`` holds.

    Headings count turn steps (``N_HEADINGS`` a circle); RGB, and depth and semantic where asked.
    """
    return [
        renderer.render(x, y, h * 2 * math.pi / N_HEADINGS, depth=depth, semantic=semantic)
        for x, y, h in poses
    ]
