# The scene `relief` opens with: every key at its default, written out as a worked example.
description: Rolling Perlin terrain with lakes, grass, rock and snow (the default scene)
terrain:
  size: 257
  seed: 1
  generator: perlin
  grid: 4
  octaves: 6
  persistence: 0.5
  lacunarity: 2.0
  max_height: 40.0
  cell_size: 1.0
  detail: 1
  water_level: 0.30   # below this the surface is drawn as a flat lake
camera:
  position: null      # null: frame the whole terrain
  target: null        # null: the terrain's centre
  fov_y: 60
light:
  type: directional
  direction: [0.8, -0.5, -0.35]   # the direction the light travels: from the left, a little behind
  ambient: 0.25
  color: [255, 255, 255]
  orbit: {enabled: false, period_s: 12.0, elevation_deg: 35.0, clockwise: false}   # Space toggles it
render:
  width: 800
  height: 600
  shading: gouraud
  background: [135, 180, 225]
  shadows: true
  shadow_map: 1024
  shadow_filter: pcf3
