description: Islands scattered over a shallow sea, with beaches and green hilltops
terrain: {size: 257, seed: 23, grid: 6, octaves: 6, persistence: 0.5, max_height: 30.0, water_level: 0.52}
materials:
  - {name: deep sea, up_to: 0.42, color: [24, 64, 132], kd: 0.7, ks: 0.6, shininess: 64}
  - {name: shallows, up_to: 0.52, color: [48, 128, 168], kd: 0.7, ks: 0.5, shininess: 48, blend: 0.03}
  - {name: beach, up_to: 0.56, color: [222, 206, 150], kd: 0.85, ks: 0.05, shininess: 8, blend: 0.02}
  - {name: jungle, up_to: 0.8, color: [56, 128, 52], kd: 0.85, ks: 0.04, shininess: 8, blend: 0.06, max_slope_deg: 50}
  - {name: peak, up_to: 1.0, color: [110, 112, 96], kd: 0.85, ks: 0.08, shininess: 16}
light: {direction: [0.6, -0.7, -0.3], ambient: 0.3}
render: {background: [160, 205, 235], ao: 0.6}
