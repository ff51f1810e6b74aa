# A stronger distant occluder (30 deg wide, elevation 0-45 deg, opaque)
# walking the horizon 0-110 deg, one frame per position (11 positions, 11 deg
# apart), after 5 empty reference frames; independent renderer seeds.
frames: 16
fps: 1
start_time: "2026-06-01T12:20:00Z"
kind: distant_occluder
render_seed: per_frame
azimuth_start_deg: 0
azimuth_end_deg: 110
elevation_deg: [0, 45]
width_deg: 30
transmission: 0
present_frames: [5, 15]
# (distant_walk's occluder changes the frame less than the 512-spp
# renderer's own noise: this one is there to test localisation above it.)
