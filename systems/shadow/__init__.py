"""The shadow pass: a shadow map of the terrain from the light, rebuilt only when the light,
the terrain or the shadow settings change. A still light costs nothing per frame.

The shadow map is the light entity's ``shadow`` component (:class:`ShadowMap`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from relief.engine.components import LIGHT_POINT
from relief.engine.jit import CLAIMS_HEAD, bands, num_threads, reset_claims
from relief.engine.threads import placement
from relief.engine.transform import look_at, perspective
from relief.engine.world import World
from relief.systems.camera import pixel_footprint, terrain_bounds
from relief.systems.generation.mesh import CHUNK, grid_shape
from relief.systems.raster.kernels import may_compile
from relief.systems.raster.primitives import band_split_kernel, chunk_rows_kernel, tiles_shape

from .heightfield import ShadowField
from .kernels import FLOAT_FIELDS, INT_FIELDS, BlockMinMax, light_classes_kernel, light_vertex_kernel, shadow_raster_kernel, tile_kernel

__all__ = ["SYSTEMS", "ShadowField", "ShadowMap", "directional_light_matrix", "install", "orthographic",
           "point_light_matrix", "shadow_system", "uses_field"]

CLASS_BUDGET = 1 << 15  # triangles a frame classes (ShadowMap.classify): about 2 ms on two cores
SLOPE_FACTOR = 2.0  # texels of depth slope added per texel of filter reach (see _slope_factor)
CONSTANT_BIAS = 2e-4  # in [0, 1] depth units
MAX_POINT_FOV = 150.0  # degrees: a point light inside the terrain's box covers at most this


@dataclass
class ShadowMap:
    """The light's shadow map and what the main pass needs to test against it."""

    size: int
    depth: np.ndarray  # (S, S) float32, biased depth in [0, 1]; +inf where nothing was drawn
    # The same map as the main pass reads it, in tiles (T, T TILE²), T = ceil(S / TILE)
    # (:func:`~relief.systems.raster.primitives.tiles_shape`); made by :meth:`retile`.
    tiles: np.ndarray | None = None
    light_from_world: np.ndarray = field(default_factory=lambda: np.eye(4))
    affine: bool = True  # an orthographic (directional) light: W = 1 everywhere
    light_tex: np.ndarray | None = None  # (N, 4) float32, each caster vertex's homogeneous (U, V, D, W)
    # The same for the vertices the main pass draws: light_tex itself when the map is drawn from
    # the frame's mesh; with the level of detail the casters are the light's own selection of
    # nodes and this follows the camera's mesh without redrawing the map.
    receiver_tex: np.ndarray | None = None
    block: np.ndarray | None = None  # (S, S, 2): the map's min and max over each PCF block
    _block_filter: BlockMinMax | None = None
    passes: int = 0  # how many times the pass has run (tests, statistics)
    # Each receiver triangle's lit fraction where all its pixels share one (1, 0; -1 where each
    # tests its own), for the map and receiver_tex as they were at placement `_classes_placement`
    # (:meth:`classify`); placements counts the writes of receiver_tex.
    classes: np.ndarray | None = None
    placements: int = 0
    classes_next: int = 0  # the first chunk of the receivers not classed yet
    _classes_placement: int = -1
    _classes_triangles: np.ndarray | None = None
    field: bool = False  # a shadow map, not a heightfield's cells (:class:`ShadowField`)
    _screen: np.ndarray | None = None
    _depth_v: np.ndarray | None = None
    _usable: np.ndarray | None = None
    _chunk_rows: np.ndarray | None = None
    _chunks: np.ndarray | None = None  # every chunk id, and the running triangle count (band split)
    _cum: np.ndarray | None = None
    _chunks_of: np.ndarray | None = None  # the mesh's chunk_start the three above were made for
    _bounds: np.ndarray | None = None
    _claims: np.ndarray | None = None  # the pass's threads' (relief.engine.jit.reset_claims)
    _setup_ints: np.ndarray | None = None  # each band's batch of cells set up (kernels._store_depth_setup)
    _setup_floats: np.ndarray | None = None
    _row_texels: np.ndarray | None = None
    _row_cost: np.ndarray | None = None
    _receiver_scratch: tuple = ()

    def retile(self) -> None:
        """Copy :attr:`depth` into :attr:`tiles` (after every pass that draws the map)."""
        shape = tiles_shape(self.size)
        if self.tiles is None or self.tiles.shape != shape:
            self.tiles = np.empty(shape, np.float32)
        tile_kernel(self.depth, self.tiles)

    def classify(self, receivers, radius: int, budget: int = CLASS_BUDGET) -> None:
        """Class the next of the receivers' triangles the main pass can leave untested, all lit
        or all hidden (:func:`~.kernels.light_classes_kernel`), for the map and receivers as
        they are now: whole chunks, about ``budget`` triangles (at least one chunk), starting
        over when the map or the receivers have changed since the last call. A directional
        light's map only (its W is 1). Triangles not yet classed are -1: tested pixel by pixel,
        as without classes, so the picture is the same at every step."""
        if self.classes_for(receivers) is None:
            n = receivers.n_triangles
            if self.classes is None or len(self.classes) != n:
                self.classes = np.empty(n, np.float32)
            self.classes.fill(-1.0)
            self._classes_placement = self.placements
            self._classes_triangles = receivers.triangles
            self.classes_next = 0
        first = last = self.classes_next
        starts, ends = receivers.chunk_start, receivers.chunk_end
        taken = 0
        while last < len(starts) and (taken < budget or last == first):
            taken += int(ends[last] - starts[last])
            last += 1
        light_classes_kernel(receivers.triangles, starts, ends, first, last, self.receiver_tex, self.depth, radius,
                             self.classes)
        self.classes_next = last

    def classes_done(self, receivers) -> bool:
        """Whether every triangle of ``receivers`` is classed for the map as it is now."""
        return self.classes_for(receivers) is not None and self.classes_next >= receivers.n_chunks

    def classes_for(self, mesh) -> np.ndarray | None:
        """:attr:`classes` if they are being found for ``mesh`` and for the map and receiver
        positions as they are now (those not classed yet -1); None otherwise (every pixel tests
        its light)."""
        if (self._classes_placement == self.placements and self._classes_triangles is mesh.triangles
                and self.classes is not None and len(self.classes) == mesh.n_triangles):
            return self.classes
        return None

    def fit(self, mesh, parts: int) -> None:
        """(Re)allocate the pass's buffers for ``mesh`` and ``parts`` bands, only when they change."""
        if self.block is None:
            self.block = np.empty((self.size, self.size, 2), np.float32)
            self._row_texels = np.zeros(self.size, np.int64)
            self._row_cost = np.zeros(self.size + 1, np.float64)
        n_vertices = mesh.n_vertices
        if self.light_tex is None or len(self.light_tex) != n_vertices:
            self.light_tex = np.empty((n_vertices, 4), np.float32)
            self._screen = np.empty((n_vertices, 2), np.int64)
            self._depth_v = np.empty(n_vertices, np.float32)
            self._usable = np.empty(n_vertices, np.bool_)
        if self._chunks_of is not mesh.chunk_start:  # a new mesh
            self._chunk_rows = np.empty((mesh.n_chunks, 3), np.int64)  # rows, and inside the light's view
            self._chunks = np.arange(mesh.n_chunks, dtype=np.int32)
            self._cum = np.zeros(mesh.n_chunks + 1, np.int64)
            self._chunks_of = mesh.chunk_start
        # every pass: a mesh kept from frame to frame (the level of detail's) changes its chunks
        np.cumsum(mesh.chunk_end - mesh.chunk_start, out=self._cum[1:])
        if self._bounds is None or len(self._bounds) != parts + 1:
            self._bounds = np.zeros(parts + 1, np.int64)
            self._claims = np.zeros(CLAIMS_HEAD + parts, np.int64)
            self._setup_ints = np.empty((parts, INT_FIELDS * CHUNK), np.int64)  # a band's batch of cells
            self._setup_floats = np.empty((parts, FLOAT_FIELDS * CHUNK), np.float64)

    def claims(self) -> np.ndarray:
        """The pass's claims, ready for numba's threads now (:func:`relief.engine.jit.reset_claims`)."""
        reset_claims(self._claims, num_threads())
        return self._claims


def orthographic(left: float, right: float, bottom: float, top: float, near: float, far: float) -> np.ndarray:
    """The ``glOrtho`` matrix (4x4 float64)."""
    m = np.eye(4)
    m[0, 0] = 2.0 / (right - left)
    m[1, 1] = 2.0 / (top - bottom)
    m[2, 2] = -2.0 / (far - near)
    m[0, 3] = -(right + left) / (right - left)
    m[1, 3] = -(top + bottom) / (top - bottom)
    m[2, 3] = -(far + near) / (far - near)
    return m


def _corners(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    return np.array([[x, y, z, 1.0] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def directional_light_matrix(direction: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Light clip from world for a directional light: an orthographic box fitted tightly to the
    bounding box ``lo``–``hi`` as seen along ``direction``."""
    d = np.asarray(direction, np.float64) / np.linalg.norm(direction)
    centre = (lo + hi) / 2.0
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    view = look_at(centre - d * 2.0 * radius, centre, (0.0, 1.0, 0.0))
    v = _corners(lo, hi) @ view.T
    pad = 1e-3 * radius
    return orthographic(v[:, 0].min() - pad, v[:, 0].max() + pad, v[:, 1].min() - pad, v[:, 1].max() + pad,
                        -v[:, 2].max() - pad, -v[:, 2].min() + pad) @ view


def point_light_matrix(position: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Light clip from world for a point light: a perspective projection from ``position``
    towards the box's centre, wide enough for the whole box (at most MAX_POINT_FOV)."""
    position = np.asarray(position, np.float64)
    centre = (lo + hi) / 2.0
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 1e-6)
    if np.linalg.norm(centre - position) < 1e-9 * radius:
        centre = centre - np.array([0.0, radius, 0.0])  # the light sits at the centre: look down
    view = look_at(position, centre, (0.0, 1.0, 0.0))
    v = _corners(lo, hi) @ view.T
    dist = -v[:, 2]  # distance in front of the light
    if (dist > 1e-6 * radius).all():
        half = max(float(np.max(np.arctan2(np.abs(v[:, 0]), dist))), float(np.max(np.arctan2(np.abs(v[:, 1]), dist))))
        fov = min(2.0 * math.degrees(half) * 1.02, MAX_POINT_FOV)
        near = max(0.9 * float(dist.min()), 1e-3 * radius)
    else:  # the light is inside the box: cover what a single frustum can
        fov = MAX_POINT_FOV
        near = 1e-3 * radius
    far = max(1.05 * float(dist.max()), near * 2.0)
    return perspective(fov, 1.0, near, far) @ view


def _slope_factor(radius: int) -> float:
    # A PCF tap `radius` texels away reads a depth up to `radius` texel-slopes nearer on a lit
    # slope; the offset must cover it.
    return SLOPE_FACTOR * (1 + radius)


def uses_field(settings) -> bool:
    """Whether the light's shadows are a heightfield's (shadow_method heightfield, either kind
    of light) rather than a shadow map's."""
    return settings.shadow_method == "heightfield"


def shadow_system(world: World) -> None:
    """Render the shadow map when the light, the casters or the shadow settings changed; with
    separate casters (the level of detail's ``shadow_caster`` mesh), only place the frame
    mesh's vertices on the map when just the camera's mesh changed. A directional light with
    ``shadow_method: heightfield`` sweeps the terrain's samples instead (:func:`_field_pass`)."""
    settings = world.resource("settings")
    terrain = world.single("terrain_shape")
    lt = world.single("light")
    light_row = world.row("light", lt)
    if not settings.shadows or not world.has(terrain, "mesh"):
        return
    receivers = world.get(terrain, "mesh")
    if uses_field(settings):
        _field_pass(world, terrain, lt, light_row, settings, receivers)
        return
    separate = world.has(terrain, "shadow_caster") and settings.lod_max_error_px > 0
    mesh = world.get(terrain, "shadow_caster") if separate else receivers
    redraw = world.changed("light", "settings", "shadow_caster" if separate else "mesh") or not world.has(lt, "shadow")
    if not redraw:
        shadow = world.get(lt, "shadow")
        if separate and world.changed("mesh"):
            _place_receivers(shadow, receivers)
            world.mark_changed("shadow")
        elif shadow.affine and not receivers.vertex_group and not shadow.classes_done(receivers) \
                and may_compile(light_classes_kernel):
            # A frame with the map and the receivers as the last one's: the light has stopped,
            # so find (a budget of them a frame) the triangles whose pixels need no test: the
            # same picture, to the bit. A grid mesh only: a frame mesh (the level of detail's)
            # changes as the camera moves, and the classes would be lost with it.
            shadow.classify(receivers, settings.pcf_radius)
        return
    lo, hi = terrain_bounds(world)
    point = int(light_row["kind"]) == LIGHT_POINT
    if point:
        light_from_world = point_light_matrix(light_row["position"], lo, hi)
    else:
        light_from_world = directional_light_matrix(light_row["direction"], lo, hi)
    if world.has(lt, "shadow") and isinstance(world.get(lt, "shadow"), ShadowMap) \
            and world.get(lt, "shadow").size == settings.shadow_map:
        shadow = world.get(lt, "shadow")
    else:
        shadow = ShadowMap(settings.shadow_map, np.full((settings.shadow_map,) * 2, np.inf, np.float32))
        world.put(lt, "shadow", shadow)
    shadow.fit(mesh, bands())
    shadow.light_from_world = light_from_world
    shadow.affine = not point
    light_vertex_kernel(mesh.work_spans(), mesh.world_pos, light_from_world, shadow.size, shadow.light_tex, shadow._screen,
                        shadow._depth_v, shadow._usable)
    chunk_rows_kernel(mesh.chunk_min, mesh.chunk_max, light_from_world, shadow.size, shadow._chunk_rows)
    band_split_kernel(shadow._chunk_rows, shadow._chunks, mesh.n_chunks, shadow._cum, shadow._row_texels,
                      shadow._row_cost, shadow._bounds)
    shadow_raster_kernel(mesh.triangles, mesh.chunk_start, mesh.chunk_end, shadow._chunk_rows, shadow._bounds,
                         shadow._screen, shadow._depth_v, shadow._usable, _slope_factor(settings.pcf_radius),
                         CONSTANT_BIAS, True, shadow._row_texels, shadow.depth, shadow.claims(), placement.team_now(),
                         grid_shape(mesh), shadow._setup_ints, shadow._setup_floats)
    shadow.retile()
    if settings.pcf_radius > 0:
        if shadow._block_filter is None or shadow._block_filter.radius != settings.pcf_radius:
            shadow._block_filter = BlockMinMax(shadow.size, settings.pcf_radius)
        shadow._block_filter(shadow.depth, shadow.block)
    if separate:
        _place_receivers(shadow, receivers)
    else:
        shadow.receiver_tex = shadow.light_tex
        shadow.placements += 1
    shadow.passes += 1
    world.mark_changed("shadow")
    world.resource("frame_stats").counters["shadow_passes"] = shadow.passes


def _field_pass(world: World, terrain: int, lt: int, light_row, settings, receivers) -> None:
    """Heightfield shadows: the swept surface when the terrain changed, the sweep when the light
    (or the surface, or the filter) changed, the drawn vertices' grid positions when the mesh did."""
    field = world.get(lt, "shadow") if world.has(lt, "shadow") else None
    h = world.get(terrain, "heightmap")
    point = int(light_row["kind"]) == LIGHT_POINT
    pyramid = settings.lod_max_error_px > 0  # nodes far away read coarser levels
    fresh = (not isinstance(field, ShadowField) or field.source is not h or field.point != point
             or field.pyramid != pyramid or world.changed("heightmap", "terrain_shape"))
    if fresh:
        shape = world.row("terrain_shape", terrain)
        water = float(shape["water_level"])
        field = ShadowField.of_heightmap(h, float(shape["cell_size"]), float(shape["max_height"]),
                                         None if water < 0 else water, point, pyramid)
        world.put(lt, "shadow", field)
    swept = fresh or world.changed("light", "settings")
    if swept:
        if point:
            field.light_point(np.asarray(light_row["position"], np.float64), settings.pcf_radius)
        else:
            direction = np.asarray(light_row["direction"], np.float64)
            field.light(-direction / np.linalg.norm(direction), settings.pcf_radius)
        world.resource("frame_stats").counters["shadow_passes"] = field.passes
    if not swept and not world.changed("mesh", "camera"):
        return  # the receivers' grid positions and their levels stand
    levels = _node_levels(world, field, receivers)
    if not swept and not world.changed("mesh") and (levels is None or np.array_equal(levels, field.placed_levels)):
        return
    field.place(receivers.world_pos, receivers.work_spans(), receivers.vertex_group, levels)
    field.classify(receivers, levels)
    world.mark_changed("shadow")


def _node_levels(world: World, field: ShadowField, mesh) -> np.ndarray | None:
    """The field level each node of a frame mesh reads (None: all read level 0): the camera's
    distance to the node sets it, so it follows the camera even while the nodes stay."""
    if field.levels == 1 or not mesh.vertex_group:
        return None
    return field.node_levels(mesh.chunk_min, mesh.chunk_max, world.row("camera")["position"], pixel_footprint(world))


def _place_receivers(shadow: ShadowMap, receivers) -> None:
    """The receivers' homogeneous shadow-map positions (their screen, depth and usable flags
    are scratch: the map is not drawn from them)."""
    n = receivers.n_vertices
    if shadow.receiver_tex is None or shadow.receiver_tex is shadow.light_tex or len(shadow.receiver_tex) != n:
        shadow.receiver_tex = np.empty((n, 4), np.float32)
        shadow._receiver_scratch = (np.empty((n, 2), np.int64), np.empty(n, np.float32), np.empty(n, np.bool_))
    light_vertex_kernel(receivers.work_spans(), receivers.world_pos, shadow.light_from_world, shadow.size, shadow.receiver_tex,
                        *shadow._receiver_scratch)
    shadow.placements += 1


def install(world: World) -> None:
    """The shadow plugin: the light's ``shadow`` map store."""
    world.register_array("shadow")


SYSTEMS = (("shadow", shadow_system),)
