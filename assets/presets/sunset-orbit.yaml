description: Demo - a low, warm sun circling the real USGS terrain (relief demo sunset-orbit -o sunset.gif)
terrain:
  heightmap: ../heightmaps/usgs_ned_real1_512.png
  max_height: 60.0
  water_level: null
materials:
  - {name: valley, up_to: 0.25, color: [104, 132, 76], kd: 0.85, ks: 0.03, shininess: 8, blend: 0.08, max_slope_deg: 58}
  - {name: forest, up_to: 0.55, color: [66, 104, 54], kd: 0.85, ks: 0.04, shininess: 8, blend: 0.08, max_slope_deg: 68}
  - {name: rock, up_to: 0.85, color: [140, 126, 110], kd: 0.9, ks: 0.08, shininess: 16, blend: 0.05}
  - {name: snow, up_to: 1.00, color: [240, 240, 246], kd: 0.9, ks: 0.25, shininess: 32, max_slope_deg: 60}
light:
  direction: [1.0, -0.25, 0.3]
  color: [255, 196, 140]
  ambient: 0.3
  orbit:
    enabled: true
    period_s: 6.0
    elevation_deg: 20.0
camera:
  far: 10000
render:
  background: [236, 178, 140]
  shadows: true
  shadow_map: 1024
  shadow_filter: pcf3
  ao: 0.8             # valleys and creases keep less of the sky's light
