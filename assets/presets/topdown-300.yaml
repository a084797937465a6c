# The source document's worst case, used by the benchmarks: a 300 x 300 map seen from straight
# above, filling the frame's height, at 800 x 600 (178 802 triangles).
description: Benchmark scene - a 300 x 300 map seen from straight above (178 802 triangles)
terrain:
  size: 300
  max_height: 40.0
camera:
  position: [149.5, 279.0, 149.5]
  target: [149.5, 0.0, 149.5]
  up: [0, 0, -1]
  fov_y: 60
render:
  width: 800
  height: 600
  shadows: true
  shadow_map: 1024      # as in the source document
  shadow_filter: none   # hard shadows, as in the source document
  shadow_method: map    # the shadow map, as in the source document (and as the OpenGL peer draws)
  sky: false            # straight down: no sky in view, and the source document's flat background
  fog: 0                # every point at about the same distance: haze would only tint
