description: Rolling desert dunes and rock outcrops under a hot, low sun
terrain: {size: 257, seed: 7, grid: 7, octaves: 4, persistence: 0.35, lacunarity: 2.3, max_height: 22.0, water_level: null}
materials:
  - {name: salt flat, up_to: 0.15, color: [226, 214, 190], kd: 0.85, ks: 0.15, shininess: 16, blend: 0.04}
  - {name: sand, up_to: 0.62, color: [214, 170, 104], kd: 0.9, ks: 0.04, shininess: 8, blend: 0.08}
  - {name: dune crest, up_to: 0.85, color: [228, 188, 120], kd: 0.9, ks: 0.05, shininess: 8, blend: 0.06}
  - {name: outcrop, up_to: 1.0, color: [156, 96, 62], kd: 0.85, ks: 0.08, shininess: 16}
light: {direction: [0.9, -0.35, -0.25], color: [255, 236, 206], ambient: 0.32}
render: {background: [214, 196, 170], ao: 0.7}
