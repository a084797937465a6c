"""Rasterization: the vertex stage (transform, classify, cull chunks) and the triangle fill.

Buffers live in the ``raster_buffers`` resource and are reallocated only when the mesh or the
frame size changes; every frame reuses them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from relief.engine.jit import CLAIMS_HEAD, bands
from relief.engine.threads import placement
from relief.engine.transform import frustum_planes
from relief.engine.world import World
from relief.systems.generation.mesh import CHUNK, grid_shape, spans

from .kernels import (
    MAX_POLY,
    N_CLIP,
    N_VARY,
    NEAR_BUCKETS,
    PAIR_FLOAT_FIELDS,
    PAIR_INT_FIELDS,
    cull_chunks_kernel,
    near_first_kernel,
    raster_kernel,
    varyings_kernel,
    vertex_kernel,
)
from .primitives import band_split_kernel, chunk_rows_kernel, tiles_shape

__all__ = ["SYSTEMS", "RasterBuffers", "draw_triangles", "ensure_targets", "install", "raster_system", "vertex_system"]


@dataclass
class RasterBuffers:
    n_vertices: int = -1
    n_chunks: int = -1
    clip: np.ndarray | None = None
    mixed: np.ndarray | None = None  # (K,) float32, -1: every chunk's pixels test their light (raster_kernel)
    no_classes: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))  # no triangle's light known
    screen: np.ndarray | None = None
    inv_w: np.ndarray | None = None
    outcode: np.ndarray | None = None
    vary: np.ndarray | None = None
    visible: np.ndarray | None = None
    cum: np.ndarray | None = None
    order_dist: np.ndarray | None = None  # near_first_kernel's scratch
    order_bucket: np.ndarray | None = None
    order_ids: np.ndarray | None = None
    order_counts: np.ndarray = field(default_factory=lambda: np.zeros(NEAR_BUCKETS + 1, np.int64))
    n_visible: int = 0
    chunk_rows: np.ndarray | None = None
    bounds: np.ndarray | None = None
    row_pixels: np.ndarray | None = None
    row_cost: np.ndarray | None = None
    poly: np.ndarray | None = None
    claims: np.ndarray = field(default_factory=lambda: np.zeros(CLAIMS_HEAD, np.int64))  # raster_kernel's threads
    p_screen: np.ndarray | None = None
    p_inv_w: np.ndarray | None = None
    p_vary: np.ndarray | None = None
    grid: np.ndarray = field(default_factory=lambda: np.zeros(2, np.int64))  # the mesh's (generation.mesh.grid_shape)
    setup_ints: np.ndarray | None = None  # each band's batch of cells set up (kernels._store_pair_setup)
    setup_floats: np.ndarray | None = None
    # Per-pixel shading's inputs (``render.shading: phong``): each pixel's triangle, the
    # barycentric weights of its vertices 0 and 1, and its lit fraction (:meth:`fit_gbuffer`).
    tri_id: np.ndarray | None = None
    bary: np.ndarray | None = None
    shade: np.ndarray | None = None
    # Stand-ins for arrays a mode does not use (numba wants an array of the right type).
    no_colors: np.ndarray = field(default_factory=lambda: np.zeros((1, 3), np.float32))
    no_shadow: tuple = field(default_factory=lambda: (np.full(tiles_shape(1), np.inf, np.float32),
                                                      np.zeros((1, 4), np.float32),
                                                      np.zeros((1, 1, 2), np.float32)))
    no_gbuffer: tuple = field(default_factory=lambda: (np.zeros((1, 1), np.int32), np.zeros((1, 1, 2), np.float32),
                                                       np.zeros((1, 1), np.float32)))

    @classmethod
    def one_chunk(cls, n_vertices: int, n_triangles: int, height: int, parts: int) -> RasterBuffers:
        """Buffers for a mesh drawn as one visible chunk that reaches every row (no culling):
        :func:`draw_triangles`, and the first-launch helper's tiny frame."""
        buffers = cls()
        buffers.fit_mesh(n_vertices, 1)
        buffers.fit_frame(height, parts)
        buffers.visible[0] = 0
        buffers.n_visible = 1 if n_triangles else 0
        buffers.cum[:] = (0, n_triangles)
        buffers.chunk_rows[0] = (np.iinfo(np.int64).min // 2, np.iinfo(np.int64).max // 2, 0)
        return buffers

    def fit_mesh(self, n_vertices: int, n_chunks: int) -> None:
        if n_vertices != self.n_vertices:
            self.clip = np.empty((n_vertices, 4), np.float32)
            self.screen = np.empty((n_vertices, 2), np.int64)
            self.inv_w = np.empty(n_vertices, np.float32)
            self.outcode = np.empty(n_vertices, np.uint8)
            self.vary = np.zeros((n_vertices, N_VARY), np.float32)
            self.n_vertices = n_vertices
        if n_chunks != self.n_chunks:
            self.mixed = np.full(n_chunks, -1.0, np.float32)
            self.visible = np.empty(n_chunks, np.int32)
            self.cum = np.zeros(n_chunks + 1, np.int64)
            self.chunk_rows = np.empty((n_chunks, 3), np.int64)  # rows, and inside the view
            self.order_dist = np.empty(n_chunks, np.float32)
            self.order_bucket = np.empty(n_chunks, np.int32)
            self.order_ids = np.empty(n_chunks, np.int32)
            self.n_chunks = n_chunks

    def fit_frame(self, height: int, parts: int) -> None:
        if self.row_pixels is None or len(self.row_pixels) != height:
            self.row_pixels = np.zeros(height, np.int64)
            self.row_cost = np.zeros(height + 1, np.float64)
        if self.bounds is None or len(self.bounds) != parts + 1:
            self.bounds = np.zeros(parts + 1, np.int64)
            self.poly = np.empty((parts, 2, MAX_POLY, N_CLIP), np.float64)
            self.p_screen = np.empty((parts, MAX_POLY, 2), np.int64)
            self.p_inv_w = np.empty((parts, MAX_POLY), np.float32)
            self.p_vary = np.zeros((parts, MAX_POLY, N_VARY), np.float32)
            self.claims = np.zeros(CLAIMS_HEAD + parts, np.int64)
            self.setup_ints = np.empty((parts, PAIR_INT_FIELDS * CHUNK), np.int64)
            self.setup_floats = np.empty((parts, PAIR_FLOAT_FIELDS * CHUNK), np.float32)

    def fit_gbuffer(self, height: int, width: int) -> None:
        if self.tri_id is None or self.tri_id.shape != (height, width):
            self.tri_id = np.zeros((height, width), np.int32)
            self.bary = np.zeros((height, width, 2), np.float32)
            self.shade = np.zeros((height, width), np.float32)

    @property
    def gbuffer(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.tri_id, self.bary, self.shade

    def draw(self, triangles, chunk_start, ranges, lit, ambient, tri_lit, tri_amb, flat: bool, shadow, radius: int,
             far: float, background, color, depth, deferred: bool = False, chunk_light=None,
             tri_light=None) -> None:
        """Premultiply the varyings, split the rows into bands of equal work, and fill the
        visible triangles into ``color`` and ``depth`` (cleared first to ``background`` and +inf).
        ``ranges`` (M, 2) are the vertex ranges the triangles use (``Mesh.work_spans``).
        ``shadow`` is the light's ShadowMap or ShadowField, or None for no shadows. With
        ``deferred`` the pixels get no colour but their triangle, weights and lit fraction in
        :attr:`gbuffer` (sized by :meth:`fit_gbuffer` first), for per-pixel shading.
        ``chunk_light`` (K,) float32, when given, is each chunk's lit fraction where the whole
        chunk has one (:meth:`~relief.systems.shadow.heightfield.ShadowField.classify`);
        ``tri_light`` (T,) float32 each triangle's (:meth:`~relief.systems.shadow.ShadowMap.classes_for`),
        read where its chunk has none."""
        self.prepare(ranges, lit, ambient, flat, shadow, deferred)
        raster_kernel(*self.raster_args(triangles, chunk_start, lit, ambient, tri_lit, tri_amb, flat, shadow, radius,
                                        far, background, color, depth, deferred, chunk_light, tri_light))

    def prepare(self, ranges, lit, ambient, flat: bool, shadow, deferred: bool) -> None:
        """The fill's two small passes: the varyings premultiplied by 1/w, the rows split into
        bands (:meth:`draw`'s arguments)."""
        light_tex = shadow.receiver_tex if shadow is not None else self.no_shadow[1]
        varyings_kernel(ranges, self.inv_w, lit, ambient, light_tex, not (flat or deferred),
                        shadow is not None, self.vary)
        band_split_kernel(self.chunk_rows, self.visible, self.n_visible, self.cum, self.row_pixels, self.row_cost,
                          self.bounds)

    def raster_args(self, triangles, chunk_start, lit, ambient, tri_lit, tri_amb, flat: bool, shadow, radius: int,
                    far: float, background, color, depth, deferred: bool, chunk_light=None,
                    tri_light=None) -> tuple:
        """:func:`raster_kernel`'s arguments, grouped as it takes them (:meth:`draw`'s arguments;
        the first-launch helper calls the kernel with them too)."""
        shadows = shadow is not None
        heightfield = shadows and shadow.field
        shadow_map, light_tex, block = self.no_shadow
        if shadows:  # a heightfield's cells are in block; its kernels read no map
            shadow_map, light_tex, block = (shadow_map if heightfield else shadow.tiles), shadow.receiver_tex, shadow.block
        soft = heightfield and shadow.disk_degrees > 0
        affine = shadow.affine if shadows else True
        tri_id, bary, shade = self.gbuffer if deferred else self.no_gbuffer
        return ((triangles, chunk_start, self.visible, self.n_visible, self.cum, self.chunk_rows, self.bounds),
                (self.clip, self.screen, self.inv_w, self.outcode, self.vary), (lit, ambient, light_tex),
                (tri_lit, tri_amb, flat),
                (shadows, affine, shadow_map, block, radius, heightfield, soft,
                 self.mixed if chunk_light is None else chunk_light,
                 self.no_classes if tri_light is None else tri_light),
                (far, color, depth, deferred, tri_id, bary, shade),
                (background, self.row_pixels), (self.poly, self.p_screen, self.p_inv_w, self.p_vary, self.claims, placement.team_now(), self.grid,
                 self.setup_ints, self.setup_floats))


def ensure_targets(world: World) -> None:
    """(Re)allocate the framebuffer and depth buffer resources at the settings' size."""
    settings = world.resource("settings")
    shape = (settings.height, settings.width)
    if not world.has_resource("framebuffer") or world.resource("framebuffer").shape[:2] != shape:
        world.insert_resource("framebuffer", np.zeros((*shape, 3), np.uint8))
        world.insert_resource("depth", np.full(shape, np.inf, np.float32))


def vertex_system(world: World) -> None:
    """Transform the mesh to clip space and find the chunks inside the view frustum."""
    terrain = world.single("terrain_shape")
    if not world.has(terrain, "mesh"):
        return
    if not world.changed("mesh", "camera", "settings"):
        return  # the vertex stage's outputs are still valid
    mesh = world.get(terrain, "mesh")
    settings = world.resource("settings")
    buffers: RasterBuffers = world.resource("raster_buffers")
    buffers.fit_mesh(mesh.n_vertices, mesh.n_chunks)
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    clip_from_world = cam_row["clip_from_view"] @ cam_row["view_from_world"]
    vertex_kernel(mesh.work_spans(), mesh.world_pos, clip_from_world, settings.width, settings.height,
                  buffers.clip, buffers.screen, buffers.inv_w, buffers.outcode)
    buffers.n_visible = cull_chunks_kernel(mesh.chunk_min, mesh.chunk_max, mesh.chunk_start, mesh.chunk_end,
                                           frustum_planes(clip_from_world), buffers.visible, buffers.cum)
    if mesh.vertex_group:
        # Chunks with vertices of their own (a frame mesh's nodes) are drawn nearest first: in a
        # low view over a big map most pixels are covered several times over, and a fragment
        # behind one already drawn is rejected before its shading and shadow lookups. (A grid
        # mesh keeps its order: its chunks share rows of vertices, read in memory order.)
        near_first_kernel(mesh.chunk_min, mesh.chunk_max, mesh.chunk_start, mesh.chunk_end,
                          np.asarray(cam_row["position"], np.float64), buffers.visible, buffers.n_visible,
                          buffers.order_dist, buffers.order_bucket, buffers.order_ids, buffers.order_counts,
                          buffers.cum)
    chunk_rows_kernel(mesh.chunk_min, mesh.chunk_max, clip_from_world, settings.height, buffers.chunk_rows)
    stats = world.resource("frame_stats")
    stats.counters["chunks_visible"] = int(buffers.n_visible)
    stats.counters["triangles_considered"] = int(buffers.cum[buffers.n_visible])


def raster_system(world: World) -> None:
    """Fill the visible triangles into the framebuffer and depth buffer."""
    ensure_targets(world)
    if not world.changed("framebuffer", "mesh", "camera", "settings", "vertex_colors", "triangle_colors", "shadow",
                         "pixel_shading"):
        return  # nothing that the picture depends on changed: keep the last frame
    settings = world.resource("settings")
    framebuffer = world.resource("framebuffer")
    depth = world.resource("depth")
    buffers: RasterBuffers = world.resource("raster_buffers")
    terrain = world.single("terrain_shape")
    cam = world.single("camera")
    cam_row = world.row("camera", cam)
    lt = world.single("light")
    background = np.asarray(settings.background, np.int64)
    if not world.has(terrain, "mesh") or buffers.clip is None:
        framebuffer[:] = background.astype(np.uint8)
        depth.fill(np.inf)
        world.mark_changed("framebuffer")
        return
    mesh = world.get(terrain, "mesh")
    buffers.fit_frame(settings.height, bands())
    flat = settings.shading == "flat"
    deferred = settings.shading == "phong"  # shaded per pixel afterwards (systems.shading.phong_system)
    none = buffers.no_colors
    lit, ambient, tri_lit, tri_amb = none, none, none, none
    if flat:
        tri_lit, tri_amb = world.get(terrain, "triangle_colors"), world.get(terrain, "triangle_ambient")
    elif deferred:
        buffers.fit_gbuffer(settings.height, settings.width)
    else:
        lit, ambient = world.get(terrain, "vertex_colors"), world.get(terrain, "vertex_ambient")
    shadow = world.get(lt, "shadow") if settings.shadows and world.has(lt, "shadow") else None
    chunk_light = shadow.chunk_light_for(mesh) if shadow is not None and shadow.field else None
    tri_light = shadow.classes_for(mesh) if shadow is not None and not shadow.field else None
    buffers.grid = grid_shape(mesh)
    buffers.draw(mesh.triangles, mesh.chunk_start, mesh.work_spans(), lit, ambient, tri_lit, tri_amb, flat, shadow,
                 settings.pcf_radius, float(cam_row["far"]), background, framebuffer, depth, deferred, chunk_light,
                 tri_light)
    world.mark_changed("framebuffer")


def draw_triangles(world_pos: np.ndarray, triangles: np.ndarray, colors: np.ndarray, clip_from_world: np.ndarray,
                   width: int, height: int, *, flat: bool = False, far: float = np.inf, parts: int = 1,
                   background=(0, 0, 0)) -> tuple[np.ndarray, np.ndarray]:
    """Rasterize arbitrary triangles in one call (allocates: for tests, tools and students, not
    for the per-frame path).

    Parameters
    ----------
    world_pos : (N, 3) float32
    triangles : (T, 3) int32, front faces counter-clockwise on screen (OpenGL's convention)
    colors : (N, 3) float32 vertex colours, or (T, 3) with ``flat=True``
    clip_from_world : (4, 4) float64
    parts : int, how many bands of rows the target is split into (threads)

    Returns
    -------
    color : (H, W, 3) uint8 and depth : (H, W) float32 (view distance, +inf where empty)
    """
    world_pos = np.ascontiguousarray(world_pos, np.float32)
    triangles = np.ascontiguousarray(triangles, np.int32).reshape(-1, 3)
    colors = np.ascontiguousarray(colors, np.float32)
    n, t = len(world_pos), len(triangles)
    buffers = RasterBuffers.one_chunk(n, t, height, parts)
    ranges = spans(n)
    vertex_kernel(ranges, world_pos, np.asarray(clip_from_world, np.float64), width, height,
                  buffers.clip, buffers.screen, buffers.inv_w, buffers.outcode)
    none = buffers.no_colors
    color = np.empty((height, width, 3), np.uint8)
    depth = np.full((height, width), np.inf, np.float32)
    buffers.draw(triangles, np.zeros(1, np.int32), ranges, none if flat else colors, none, colors if flat else none,
                 none, flat, None, 0, float(far), np.asarray(background, np.int64), color, depth)
    return color, depth


def install(world: World) -> None:
    """The raster plugin: its per-frame buffers (the framebuffer and depth buffer are allocated
    at the settings' size by the raster system itself)."""
    world.insert_resource("raster_buffers", RasterBuffers())


SYSTEMS = (("raster", vertex_system), ("raster", raster_system))
