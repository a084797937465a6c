description: A steep alpine range - sharp rock ridges, snowfields and deep valleys
terrain: {size: 257, seed: 4, grid: 4, octaves: 7, persistence: 0.5, lacunarity: 2.1, max_height: 70.0, water_level: 0.12}
materials:
  - {name: lake, up_to: 0.12, color: [40, 80, 130], kd: 0.7, ks: 0.6, shininess: 64}
  - {name: forest, up_to: 0.38, color: [48, 92, 50], kd: 0.8, ks: 0.03, shininess: 8, blend: 0.06, max_slope_deg: 64}
  - {name: scree, up_to: 0.58, color: [122, 116, 108], kd: 0.8, ks: 0.08, shininess: 16, blend: 0.06}
  - {name: rock, up_to: 0.72, color: [100, 96, 92], kd: 0.85, ks: 0.1, shininess: 16, blend: 0.04}
  - {name: snow, up_to: 1.0, color: [246, 248, 252], kd: 0.9, ks: 0.35, shininess: 32, max_slope_deg: 62}
light: {direction: [0.75, -0.45, -0.5], ambient: 0.28}
render: {background: [150, 190, 230], ao: 0.8}
