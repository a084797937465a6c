description: Gentle green hills with a few ponds, soft afternoon light
terrain: {size: 257, seed: 11, grid: 3, octaves: 5, persistence: 0.42, max_height: 26.0, water_level: 0.18}
materials:
  - {name: pond, up_to: 0.18, color: [52, 98, 160], kd: 0.7, ks: 0.5, shininess: 48}
  - {name: meadow, up_to: 0.55, color: [96, 156, 70], kd: 0.85, ks: 0.04, shininess: 8, blend: 0.08}
  - {name: pasture, up_to: 0.8, color: [120, 168, 84], kd: 0.85, ks: 0.04, shininess: 8, blend: 0.08}
  - {name: heath, up_to: 1.0, color: [138, 150, 90], kd: 0.85, ks: 0.05, shininess: 8}
light: {direction: [0.7, -0.55, -0.45], color: [255, 246, 228], ambient: 0.3}
render: {shadow_filter: pcf5, ao: 0.6}
