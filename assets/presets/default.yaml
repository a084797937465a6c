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
camera:
  position: null      # null: frame the whole terrain
  target: null        # null: the terrain's centre
  fov_y: 60
light:
  type: directional
  direction: [-0.6, -0.5, -0.4]
  ambient: 0.18
render:
  width: 800
  height: 600
  shading: gouraud
  background: [135, 180, 225]
