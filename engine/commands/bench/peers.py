"""Relief against what a user without a GPU would otherwise pick, timed in one process.

``relief bench --peer gl``: the same scene (mesh, camera, light, shadow map size, shading
formula, resolution) drawn by OpenGL through Mesa's llvmpipe — a multi-threaded, LLVM-compiled
CPU rasterizer — with moderngl on a headless EGL context, reading the picture back into a
numpy array every frame. ``relief bench --noise``: a 4096² 6-octave fBm heightmap against
pyfastnoisesimd (FastNoiseSIMD, SIMD C++). Both peers are optional (``pip install -e '.[bench]'``;
pyfastnoisesimd needs its own install steps, see the README); the product does not import them.

Frames (or maps) of Relief and of the peer alternate in blocks, so that the machine's noise
hits both alike, and the report gives each one's median and their ratio.
"""

from __future__ import annotations

import os
import statistics
import time

import numpy as np

from relief.engine.commands.bench import BenchScene
from relief.engine.components import LIGHT_POINT
from relief.engine.errors import ReliefError
from relief.engine.jit import num_threads
from relief.engine.preset import apply_overrides
from relief.engine.threads import spread_threads
from relief.systems.camera import terrain_bounds
from relief.systems.shading import layers_bands, light_vector, tints_water
from relief.systems.shadow import _slope_factor, directional_light_matrix, point_light_matrix, uses_field

BLOCK = 10  # frames of one renderer before the other's turn

PYFASTNOISESIMD_INSTALL = ("pip install setuptools wheel && pip install --no-build-isolation pyfastnoisesimd")


# --- noise -------------------------------------------------------------------------------------

def _fastnoise():
    if not hasattr(np, "product"):
        np.product = np.prod  # pyfastnoisesimd 0.4 still calls np.product, which numpy 2 removed
    try:
        import pyfastnoisesimd
    except ImportError as exc:
        raise ReliefError(f"relief bench --noise compares against pyfastnoisesimd, which is not installed "
                          f"({exc}); install it with: {PYFASTNOISESIMD_INSTALL}") from None
    return pyfastnoisesimd


def noise_bench(size: int = 4096, octaves: int = 6, repeats: int = 5, grid: float = 8.0, seed: int = 1) -> dict:
    """Median seconds of Relief's fBm map and of pyfastnoisesimd's Perlin fBm grid of the same
    size, octaves, lacunarity 2, gain 0.5 and base frequency, both on ``num_threads()`` threads,
    alternating run by run (after one warm-up each)."""
    from relief.systems.generation.noise import fbm, normalise

    fns = _fastnoise()
    threads = num_threads()
    peer = fns.Noise(seed=seed, numWorkers=threads)
    peer.noiseType = fns.NoiseType.PerlinFractal
    peer.fractal.fractalType = fns.FractalType.FBM
    peer.fractal.octaves = octaves
    peer.fractal.lacunarity = 2.0
    peer.fractal.gain = 0.5
    peer.frequency = grid / size
    peer.perturb.perturbType = fns.PerturbType.NoPerturb

    def relief_raw():
        return fbm(size, seed, grid, octaves, 0.5, 2.0)

    def peer_raw():
        return peer.genAsGrid([1, size, size])

    relief_raw()
    peer_raw()  # warm-up: JIT compilation or cache loading, first-touch of the peer's pools
    times: dict[str, list[float]] = {"relief": [], "relief_heightmap": [], "peer": []}
    raw = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        raw = relief_raw()
        t1 = time.perf_counter()
        normalise(raw)
        t2 = time.perf_counter()
        peer_raw()
        t3 = time.perf_counter()
        times["relief"].append(t1 - t0)
        times["relief_heightmap"].append(t2 - t0)
        times["peer"].append(t3 - t2)
    med = {k: statistics.median(v) for k, v in times.items()}
    return {
        "size": size, "octaves": octaves, "grid": grid, "repeats": repeats, "threads": threads,
        "relief_s": med["relief"], "relief_heightmap_s": med["relief_heightmap"], "peer_s": med["peer"],
        "ratio": med["relief"] / med["peer"], "peer": f"pyfastnoisesimd {fns.__version__} ({fns.extension.SIMD_LEVEL})",
    }


def print_noise(r: dict) -> None:
    n = r["size"]
    print(f"{n}x{n} fBm, {r['octaves']} octaves, {r['threads']} threads, median of {r['repeats']}, alternating")
    print(f"  relief          {r['relief_s'] * 1e3:8.1f} ms   float64 map ({r['relief_heightmap_s'] * 1e3:.1f} ms with "
          "normalising it into the float32 heightmap)")
    print(f"  peer            {r['peer_s'] * 1e3:8.1f} ms   float32 map   [{r['peer']}]")
    print(f"  relief / peer   {r['ratio']:8.2f}x")


# --- OpenGL on llvmpipe -----------------------------------------------------------------------

_SHADOW_VS = """
#version 330
uniform mat4 u_light;
in vec3 in_pos;
void main() { gl_Position = u_light * vec4(in_pos, 1.0); }
"""
_SHADOW_FS = """
#version 330
void main() {}
"""
# The DESIGN.md formula per vertex (Gouraud), as systems/shading.py computes it.
_MAIN_VS = """
#version 330
uniform mat4 u_clip;
uniform mat4 u_shadow;
uniform vec3 u_light;
uniform int u_point;
uniform vec3 u_eye;
uniform vec3 u_light_color;
uniform float u_ambient;
uniform vec3 u_color[16];
uniform float u_kd[16];
uniform float u_ks[16];
uniform float u_shininess[16];
in vec3 in_pos;
in vec3 in_normal;
in int in_band;
out vec3 v_lit;
out vec3 v_ambient;
out vec4 v_shadow;
void main() {
    vec3 L = u_point == 1 ? normalize(u_light - in_pos) : u_light;
    vec3 V = normalize(u_eye - in_pos);
    float ndl = dot(in_normal, L);
    float diffuse = 0.0;
    float s = 0.0;
    if (ndl > 0.0) {
        diffuse = u_kd[in_band] * ndl;
        float ndh = dot(in_normal, normalize(L + V));
        if (ndh > 0.0) s = 255.0 * u_ks[in_band] * pow(ndh, u_shininess[in_band]);
    }
    vec3 base = u_color[in_band];
    v_lit = clamp(base * (u_ambient + diffuse * u_light_color) + s * u_light_color, 0.0, 255.0) / 255.0;
    v_ambient = clamp(base * u_ambient, 0.0, 255.0) / 255.0;
    v_shadow = u_shadow * vec4(in_pos, 1.0);
    gl_Position = u_clip * vec4(in_pos, 1.0);
}
"""
_MAIN_FS = """
#version 330
uniform sampler2DShadow u_map;
uniform int u_shadows;
uniform int u_radius;
uniform float u_texel;
in vec3 v_lit;
in vec3 v_ambient;
in vec4 v_shadow;
out vec4 f_color;
void main() {
    float s = 1.0;
    if (u_shadows == 1) {
        if (u_radius == 0) {
            s = textureProj(u_map, v_shadow);
        } else {
            s = 0.0;
            for (int dy = -u_radius; dy <= u_radius; dy++)
                for (int dx = -u_radius; dx <= u_radius; dx++)
                    s += textureProj(u_map, v_shadow + vec4(dx, dy, 0.0, 0.0) * (u_texel * v_shadow.w));
            s /= float((2 * u_radius + 1) * (2 * u_radius + 1));
        }
    }
    f_color = vec4(mix(v_ambient, v_lit, s), 1.0);
}
"""

# NDC [-1, 1] to texture and depth [0, 1].
_BIAS = np.array([[0.5, 0, 0, 0.5], [0, 0.5, 0, 0.5], [0, 0, 0.5, 0.5], [0, 0, 0, 1.0]])


def _mat(m: np.ndarray) -> bytes:
    return np.ascontiguousarray(np.asarray(m, np.float64).T, np.float32).tobytes()  # GLSL is column-major


def gl_context():
    """A headless OpenGL 3.3 context on Mesa's llvmpipe (EGL), or a ReliefError saying what is missing."""
    os.environ.setdefault("LIBGL_ALWAYS_SOFTWARE", "1")
    os.environ.setdefault("GALLIUM_DRIVER", "llvmpipe")
    os.environ.setdefault("LP_NUM_THREADS", str(num_threads()))  # llvmpipe's rasterizer threads, as Relief's
    try:
        import moderngl
    except ImportError:
        raise ReliefError("relief bench --peer gl needs moderngl: pip install -e '.[bench]'") from None
    try:
        ctx = moderngl.create_standalone_context(backend="egl", require=330)
    except Exception as exc:  # moderngl raises plain Exceptions for a missing EGL or driver
        raise ReliefError(f"relief bench --peer gl: no headless OpenGL context ({exc}); on Debian install "
                          "libegl1 libegl-mesa0 libgl1-mesa-dri libgbm1 libglx-mesa0") from None
    renderer = ctx.info["GL_RENDERER"]
    if "llvmpipe" not in renderer:
        ctx.release()
        raise ReliefError(f"relief bench --peer gl: expected Mesa's llvmpipe, got {renderer!r}")
    return ctx


class GLPeer:
    """The scene of a built Relief world, drawn by OpenGL (moderngl, llvmpipe): a shadow pass
    into a depth texture of the same size (front faces, slope-scaled polygon offset), then the
    main pass with Gouraud shading in the vertex shader and the shadow test (1 tap, or the same
    PCF square) per fragment, then ``glReadPixels`` into a numpy array."""

    def __init__(self, world, moving_light: bool = False) -> None:
        scene = world.resource("scene")
        settings = world.resource("settings")
        mesh = world.get(scene.terrain, "mesh")
        bands = world.get(scene.terrain, "materials")
        if settings.shading != "gouraud":
            raise ReliefError(f"relief bench --peer gl: the OpenGL peer draws Gouraud shading only; "
                              f"got render.shading: {settings.shading}")
        if settings.shadows and uses_field(settings):
            raise ReliefError("relief bench --peer gl: the OpenGL peer draws shadow maps only; got "
                              "render.shadow_method: heightfield (use --set render.shadow_method=map)")
        if settings.sky or settings.fog > 0:
            raise ReliefError("relief bench --peer gl: the OpenGL peer draws a flat background without haze; got "
                              "render.sky or render.fog (use --set render.sky=false --set render.fog=0)")
        if tints_water(bands, float(world.get(scene.terrain, "terrain_shape", "water_level"))):
            raise ReliefError("relief bench --peer gl: the OpenGL peer draws opaque water; got a water band with "
                              "clear_depth > 0 (use --set materials.N.clear_depth=0)")
        if settings.ao > 0:
            raise ReliefError("relief bench --peer gl: the OpenGL peer draws no ambient occlusion; got render.ao "
                              f"{settings.ao:g} (use --set render.ao=0)")
        if layers_bands(bands):
            raise ReliefError("relief bench --peer gl: the OpenGL peer draws one band per vertex; got materials with "
                              "blend > 0 or max_slope_deg < 90 (use --set materials.N.blend=0 and "
                              "materials.N.max_slope_deg=90)")
        if len(bands) > 16:
            raise ReliefError(f"relief bench --peer gl: at most 16 material bands, got {len(bands)}")
        self.ctx = ctx = gl_context()
        import moderngl  # gl_context() has checked it is installed
        self.renderer = f"{ctx.info['GL_RENDERER']}, {ctx.info['GL_VERSION']}"
        cam, lt = scene.camera, scene.light
        self.width, self.height = settings.width, settings.height
        self.shadows = bool(settings.shadows)
        self.moving_light = moving_light
        self.point = int(world.get(lt, "light", "kind")) == LIGHT_POINT
        self.direction = np.array(world.get(lt, "light", "direction"), np.float64)
        self.position = np.array(world.get(lt, "light", "position"), np.float64)
        self.bounds = terrain_bounds(world)
        self.frame_ms: list[float] = []

        self.main = ctx.program(vertex_shader=_MAIN_VS, fragment_shader=_MAIN_FS)
        self.depth_only = ctx.program(vertex_shader=_SHADOW_VS, fragment_shader=_SHADOW_FS)
        pos = ctx.buffer(np.ascontiguousarray(mesh.world_pos, np.float32).tobytes())
        nrm = ctx.buffer(np.ascontiguousarray(mesh.normals, np.float32).tobytes())
        band = ctx.buffer(np.ascontiguousarray(mesh.band, np.int32).tobytes())
        ibo = ctx.buffer(np.ascontiguousarray(mesh.triangles, np.uint32).tobytes())
        self.vao = ctx.vertex_array(self.main, [(pos, "3f", "in_pos"), (nrm, "3f", "in_normal"), (band, "1i", "in_band")],
                                    ibo, index_element_size=4)
        self.shadow_vao = ctx.vertex_array(self.depth_only, [(pos, "3f", "in_pos")], ibo, index_element_size=4)

        m = self.main
        m["u_clip"].write(_mat(world.get(cam, "camera", "clip_from_view") @ world.get(cam, "camera", "view_from_world")))
        m["u_eye"].value = tuple(float(v) for v in world.get(cam, "camera", "position"))
        m["u_point"].value = int(self.point)
        m["u_light_color"].value = tuple(float(v) / 255.0 for v in world.get(lt, "light", "color"))
        m["u_ambient"].value = float(world.get(lt, "light", "ambient"))
        k = len(bands)
        m["u_color"].write(np.vstack([bands["color"], np.zeros((16 - k, 3))]).astype(np.float32).tobytes())
        for name, field in (("u_kd", "kd"), ("u_ks", "ks"), ("u_shininess", "shininess")):
            m[name].write(np.concatenate([bands[field], np.zeros(16 - k)]).astype(np.float32).tobytes())
        m["u_shadows"].value = int(self.shadows)
        m["u_radius"].value = int(settings.pcf_radius)
        size = int(settings.shadow_map)
        m["u_texel"].value = 1.0 / size

        self.shadow_tex = ctx.depth_texture((size, size))
        self.shadow_tex.compare_func = "<="
        self.shadow_tex.filter = (moderngl.NEAREST, moderngl.NEAREST)  # one texel per tap, as Relief's test
        self.shadow_tex.repeat_x = self.shadow_tex.repeat_y = False
        self.shadow_fbo = ctx.framebuffer(depth_attachment=self.shadow_tex)
        self.slope = float(_slope_factor(int(settings.pcf_radius)))
        self.fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((self.width, self.height), 3)],
                                   depth_attachment=ctx.depth_renderbuffer((self.width, self.height)))
        self.background = tuple(float(c) / 255.0 for c in settings.background)
        self.pixels = np.empty((self.height, self.width, 3), np.uint8)  # bottom row first, as GL reads
        self._shadow_valid = False
        ctx.enable(moderngl.DEPTH_TEST | moderngl.CULL_FACE)
        ctx.front_face = "ccw"
        ctx.cull_face = "back"

    def _shadow_pass(self) -> None:
        lo, hi = self.bounds
        if self.point:
            light_from_world = point_light_matrix(self.position, lo, hi)
        else:
            light_from_world = directional_light_matrix(self.direction, lo, hi)
        self.depth_only["u_light"].write(_mat(light_from_world))
        self.main["u_shadow"].write(_mat(_BIAS @ light_from_world))
        kind = 1 if self.point else 0
        self.main["u_light"].value = tuple(float(v) for v in light_vector(kind, self.direction, self.position))
        if self.shadows:
            self.shadow_fbo.use()
            self.shadow_fbo.clear(depth=1.0)
            self.ctx.polygon_offset = (self.slope, 1.0)
            self.shadow_vao.render()
            self.ctx.polygon_offset = (0.0, 0.0)
            self.shadow_tex.use(0)
            self.main["u_map"].value = 0
        self._shadow_valid = True

    def frame(self) -> float:
        """One frame (the light turns first with ``moving_light``, as in :class:`BenchScene`);
        returns its milliseconds, readback included."""
        start = time.perf_counter()
        if self.moving_light:
            c, s = np.cos(0.01), np.sin(0.01)
            d = self.direction
            self.direction = np.array([c * d[0] + s * d[2], d[1], -s * d[0] + c * d[2]])
            self._shadow_valid = False
        if not self._shadow_valid:
            self._shadow_pass()
        self.fbo.use()
        self.fbo.clear(*self.background, 1.0, depth=1.0)
        self.vao.render()
        self.fbo.read_into(self.pixels, components=3)
        ms = (time.perf_counter() - start) * 1e3
        self.frame_ms.append(ms)
        return ms

    def image(self) -> np.ndarray:
        """The last frame, top row first (as Relief's framebuffer)."""
        return self.pixels[::-1]

    def release(self) -> None:
        self.ctx.release()


def peer_bench(preset: dict, frames: int, moving_light: bool = False) -> dict:
    """Relief's and llvmpipe's median frame times on ``preset``, in alternating blocks; both
    draw a shadow map (``render.shadow_method: map``), a flat background without haze, opaque
    water (``clear_depth: 0``) and hard bands (``blend: 0``, ``max_slope_deg: 90``), which is what
    the peer draws."""
    opaque = [f"materials.{i}.clear_depth=0" for i, band in enumerate(preset["materials"]) if band.get("water")]
    hard = [f"materials.{i}.{key}" for i in range(len(preset["materials"])) for key in ("blend=0", "max_slope_deg=90")]
    preset = apply_overrides(preset, ["render.shadow_method=map", "render.sky=false", "render.fog=0", "render.ao=0",
                                      *opaque, *hard],
                             "relief bench --peer gl")
    relief = BenchScene(preset, moving_light)
    peer = GLPeer(relief.world, moving_light)
    try:
        peer.frame()  # warm-up: llvmpipe compiles its shaders on the first draw
        peer.frame_ms.clear()
        while len(relief.frame_ms) < frames:
            with spread_threads():  # ours only: llvmpipe's threads keep every CPU
                for _ in range(min(BLOCK, frames - len(relief.frame_ms))):
                    relief.frame()
            for _ in range(min(BLOCK, frames - len(peer.frame_ms))):
                peer.frame()
        image = peer.image()
        agree = float(np.mean(np.abs(image.astype(np.int16) - relief.world.resource("framebuffer").astype(np.int16))))
    finally:
        peer.release()
    settings = relief.world.resource("settings")
    mesh = relief.world.get(relief.world.resource("scene").terrain, "mesh")
    r, p = statistics.median(relief.frame_ms), statistics.median(peer.frame_ms)
    paired = block_ratios(relief.frame_ms, peer.frame_ms)
    return {
        "width": settings.width, "height": settings.height, "triangles": mesh.n_triangles,
        "shadows": bool(settings.shadows), "shadow_map": int(settings.shadow_map), "shadow_filter": settings.shadow_filter,
        "moving_light": moving_light, "frames": frames, "threads": num_threads(),
        "relief_ms": r, "peer_ms": p, "ratio": r / p, "peer": peer.renderer,
        "paired_ratio": statistics.median(paired), "block_ratios": paired,
        "relief_systems_ms": {k: statistics.median(v) for k, v in relief.per_system.items()},
        "mean_abs_difference": agree,
    }


def block_ratios(ours: list[float], theirs: list[float]) -> list[float]:
    """The ratio of each block's median frame to the next block's of the peer (blocks of
    :data:`BLOCK` frames, as they alternate): a busy spell of the shared machine slows the
    blocks on either side of it alike, so the median of these paired ratios is steadier than
    the ratio of the two medians when the machine's speed swings from second to second."""
    n = min(len(ours), len(theirs)) // BLOCK
    return [statistics.median(ours[k * BLOCK:(k + 1) * BLOCK]) / statistics.median(theirs[k * BLOCK:(k + 1) * BLOCK])
            for k in range(n)] or [statistics.median(ours) / statistics.median(theirs)]


def print_peer(r: dict) -> None:
    light = "moving light" if r["moving_light"] else "still light"
    shadows = f"shadow maps ({r['shadow_map']}², {r['shadow_filter']}), {light}" if r["shadows"] else "no shadows"
    print(f"{r['source']}: {r['width']}x{r['height']}, {r['triangles']:,} triangles, {shadows}, {r['threads']} threads, "
          f"{r['frames']} frames each in alternating blocks of {BLOCK}")
    print(f"  relief         {r['relief_ms']:8.2f} ms median frame (present to a pygame surface included)")
    print(f"  OpenGL peer    {r['peer_ms']:8.2f} ms median frame (readback to numpy included)   [{r['peer']}]")
    print(f"  relief / peer  {r['ratio']:8.3f}x   (block by block: median {r['paired_ratio']:.3f}x, "
          f"{min(r['block_ratios']):.3f}-{max(r['block_ratios']):.3f}x)")
    print(f"  pictures differ by {r['mean_abs_difference']:.2f} levels per channel on average")
