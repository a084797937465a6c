description: Real terrain, a USGS National Elevation Dataset sample (512 x 512)
terrain:
  heightmap: ../heightmaps/usgs_ned_real1_512.png
  max_height: 60.0
  water_level: null   # no water band: keep every valley floor
materials:
  - {name: valley, up_to: 0.25, color: [96, 128, 72], kd: 0.8, ks: 0.03, shininess: 8, blend: 0.08, max_slope_deg: 58}
  - {name: forest, up_to: 0.55, color: [62, 100, 52], kd: 0.8, ks: 0.04, shininess: 8, blend: 0.08, max_slope_deg: 68}
  - {name: rock, up_to: 0.85, color: [130, 118, 104], kd: 0.85, ks: 0.08, shininess: 16, blend: 0.05}
  - {name: snow, up_to: 1.00, color: [240, 240, 246], kd: 0.9, ks: 0.25, shininess: 32, max_slope_deg: 60}
light:
  direction: [-0.5, -0.55, 0.45]
camera:
  far: 10000
render:
  ao: 0.8   # ambient occlusion: valleys and creases keep less of the sky's light
