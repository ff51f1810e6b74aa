# umbrad configuration: one V4L2 camera watching the light around a known object.
#
# Check it with `umbrad --check-config FILE` (it prints every effective
# setting). Every key is checked: an unknown or misspelt key is an error naming
# the file, the line and the key, never silently ignored. Relative paths are
# relative to this file's directory. The full schema is in daemon/config.h.

# Where events, maps and status go (one subdirectory per camera). Leave it out
# under systemd: the unit's StateDirectory= ($STATE_DIRECTORY) is used.
# state_dir: /var/lib/umbrad

log_level: info                  # trace | debug | info | warn | error

# MQTT events and state, Home Assistant discovery, Prometheus /metrics
# (docs/MONITORING.md). Absent = off. The systemd unit allows loopback only.
# mqtt: {host: localhost, topic_prefix: umbra, discovery_prefix: homeassistant}
# metrics: {listen: 127.0.0.1:9478}
# The live web view (docs/WEB.md): http://127.0.0.1:8478/; password_file = basic auth.
# http: {listen: 127.0.0.1:8478, password_file: ""}

# Settings shared by every camera; a camera entry may override any of them,
# key by key (a camera's `detection: {false_alarm: 1.0e-4}` keeps min_texels).
defaults:
  scene: /usr/local/etc/umbrad/scene.yaml  # the object, its surfaces and the calibrated camera
  # model: /usr/local/etc/umbrad/scene.model   # a prebuilt transport model (`umbra build SCENE -o MODEL`);
  #                                   # with a scene too it is the cache to load or build into

  v4l2:
    width: 640
    height: 480
    format: auto                 # or one of YUYV, MJPG, GREY, Y16 (what the capture decodes; the camera must offer it)
    buffers: 4
    timeout_s: 2                 # no frame for this long = camera lost (reopened with back-off)
    manual_exposure: true        # auto exposure, auto gain and auto white balance off first
    controls:                    # then these, in this order (names from `v4l2-ctl --list-ctrls`,
      exposure_time_absolute: 200  # or numeric ids such as "0x009a0902": 200)
      gain: 0
      white_balance_temperature: 4600
      power_line_frequency: 1    # 50 Hz mains: 1, 60 Hz: 2
  fps: 15                        # requested frame rate (0 = the driver's)
  reconnect: {initial_s: 0.5, max_s: 30}

  reference:
    policy: fixed                # fixed: mean of the first `frames` frames | file | ema | lag
    frames: 10
    # file: /usr/local/etc/umbrad/reference.png   # policy: file
    # time_constant_s: 60               # policy: ema
    # lag_frames: 30                    # policy: lag
  gain: {compensate: true, rebaseline_fraction: 0.25}   # |gain - 1| above 0.25: lights switched,
                                                        # re-baseline the reference
  filter: {kind: kalman, window: 8, process_noise: 0.05}   # none | mean | kalman
  detection: {false_alarm: 1.0e-3, min_texels: 1}          # false alarms per map, in (0, 1)
  # detection: {smoothing_deg: 5, coarse_smoothing_deg: 20}  # the two matched filters (0 = no coarse one)
  # The solve's lambdas, used instead of the scene's (B is refactored at
  # start-up, about 0.1 s). Weaker than a single map needs, because the
  # matched filter and the temporal filter smooth; re-tune with `umbra replay`.
  regularization: {lambda_s: 1.0e-2, lambda_r: 1.0e-4}
  events: {min_frames: 3, event_gap: 5, gate_deg: 25}
  maps: {write: events, every: 10, max_files: 2000, max_bytes: 1073741824}   # none | all | every | events

  hooks:                         # argv lists, run with the event's fields; [] = none
    on_start: []                 # e.g. [/usr/local/bin/notify-event, --start]
    on_end: []
    on_camera_lost: []
    on_camera_found: []
    timeout_s: 10
  status: {interval_s: 5}
  queue: {max_frames: 16}        # frames waiting for the solver; when full, frames are skipped (counted)
  camera_moved: {check_every: 10, threshold_px: 1.0, compensate: true}   # compensate: undo sub-pixel shifts

cameras:
  - name: front                  # letters, digits, _ and -; names the camera's state subdirectory
    source: v4l2:/dev/video0     # better: a stable name from /dev/v4l/by-id/
    # detection: {false_alarm: 1.0e-4}   # per-camera overrides go here
