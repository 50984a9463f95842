# Example rig file for rigsync-estimator and rigsync-tags: only site.origin is required (see estimator/README.md).
site:
  origin: {lat_deg: 45.0, lon_deg: 5.0, alt_m: 200.0}   # WGS84; the site frame is ENU at this point

camera:                      # Allied Vision Manta G-504B with a 12 mm lens (illustrative intrinsics)
  model: pinhole             # pinhole: plumb-bob [k1, k2, p1, p2, k3]; equidistant: [k1, k2, k3, k4]
  width: 2452
  height: 2056
  fx: 2400.0
  fy: 2400.0
  cx: 1226.0
  cy: 1028.0
  distortion: [0, 0, 0, 0, 0]
  pixel_noise_px: 0.5        # 1-sigma corner noise
  q_body_from_cam: [0.5, -0.5, 0.5, -0.5]   # w, x, y, z: camera z (optical axis) along body x (forward)
  p_cam_in_body_m: [0.10, 0.0, 0.05]         # camera centre in the IMU (body) frame

tags:
  family: tag36h11
  default_size_m: 0.16
  map:                       # tag centres in the site frame; the tag's z axis points out of its face
    - {id: 0, size_m: 0.16, p_tag_in_site_m: [5.0, 0.0, 1.2], q_site_from_tag: [0.5, 0.5, -0.5, -0.5]}
    - {id: 1, p_tag_in_site_m: [0.0, 5.0, 1.2], q_site_from_tag: [0.7071067811865476, 0.7071067811865476, 0.0, 0.0]}
