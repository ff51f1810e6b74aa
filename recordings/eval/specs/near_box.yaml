# A box (15 cm, albedo 0.3) appearing 0.45 m behind the bunny, in the camera's
# view, after 5 empty frames: a change in the scene itself, which the
# distant-light model cannot explain (it should raise one unexplained_change
# and no occluder event). Independent renderer seeds.
frames: 12
fps: 1
start_time: "2026-06-01T12:30:00Z"
kind: near_object
render_seed: per_frame
box_center: [0, 0.45]
box_size_m: [0.15, 0.15, 0.15]
albedo: 0.3
present_frames: [5, 11]
