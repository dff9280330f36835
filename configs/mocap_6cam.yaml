# yaml-language-server: $schema=connection.schema.json
# Real-time markerless motion capture on six cameras (paper Fig. 15, issue 10):
#
#   PC 0  rpv.sync        vertical-sync clock: sends the FSS to the camera PCs
#   PC 1-6 mocap.capture  one camera each: capture 320x240 YUV422 (the built-in synthetic
#                         studio, or a recorded session), 2-D blob tracking
#   PC 7  mocap.integrate 3-D per point, viewpoint selection, filter, IK, occlusion
#                         prediction; writes the run folder (points, BVH, mosaic, report)
#
# The predicted blobs of the next frame, projected into every camera with their predicted
# visibility (Z-buffer), go back from PC 7 to the camera PCs as async data, for the next
# frame's initial labelling and occlusion test.
#
# To replay a recorded session folder (mocap synth -o DIR, or your own footage in that
# layout) instead of the studio, change ONE line below: `session: null` -> `session: DIR`.
#
#   rpv-sim configs/mocap_6cam.yaml              # ~35 s: 600 frames (20 s) live + set-up
#   rpv-sim configs/mocap_6cam.yaml --realtime   # nodes under SCHED_FIFO: on a machine that
#                                                # other work loads too, no frames dropped
#
# At the end PC 7 prints `run_folder=...`: mosaic.mp4, report.md, report.json,
# points3d.json, points3d.csv, motion.bvh. scripts/bench_mocap.py runs 900 frames.
cluster:
  name: mocap6
  frame_rate: 30
  sync: 0
  frames: 600
  error_mode: data_missing
  # 4 buffers: an integration node behind its cameras holds three frames of each input
  # (docs/runtime.md, "Overload policy"); the camera needs a fourth to capture.
  buffers: 4
nodes:
  0: {keyword: rpv.sync}
  1: &camera
    keyword: mocap.capture
    # The camera index (1-based) is the PC number unless `camera:` is given.
    # A camera may die mid-run (killed, crashed): the cluster carries on with the others
    # (the integration node's `min_sources`), restarts it, and re-admits its frames.
    optional: true
    restart: true
    args: &studio
      session: null        # a session folder replaces the synthetic studio
      cameras: 6           # studio rig size
      motion: turn         # studio motion: wave, walk, turn, cross, reach
      seed: 0
      # Render the studio frames before the first FSS, as a camera's capture costs no CPU
      # (live rendering is ~1.3 ms a frame per camera; false renders each frame at its FSS).
      prerender: true
    outputs:
      # per point: u, v (px), visible, occluded, confidence, area (px)
      blobs: {shape: [6, 6], dtype: float32}
      image: {shape: [240, 320, 2], dtype: uint8}   # the YUV422 frame, for the mosaic
    async_inputs:
      # The prediction projected into every camera: (cameras, 6, 6) u, v (px), visible 0/1,
      # du, dv (px a frame) and the frame it is for (the camera ages it to its own frame)
      views: {from: 7.views}
  2: *camera
  3: *camera
  4: *camera
  5: *camera
  6: *camera
  7:
    keyword: mocap.integrate
    min_sources: 2          # 3-D needs two views: go on with the cameras that arrived
    args:
      <<: *studio
      out: runs/mocap_6cam  # the run folder (also named in the node summary and on stderr)
      mosaic: true
      mosaic_every: 3       # every 3rd frame, played at 10 fps
      mosaic_mode: deferred # kept during the run, composed and encoded after it (~9 ms a frame)
      figure: lines         # the fitted figure as lines (capsules cost ~7x more to draw)
      # The silhouette foot model (docs/fusion.md), as offline: ~1.5 ms CPU a frame of the
      # node's ~3.3 on the 2-core AMD EPYC (family 26); live it took the feet from 18-21 to
      # 14-17 mm median (scripts/bench_mocap.py --only idle, other work on the machine). A
      # frame that starts over foot_model_shed frame times late skips it (node summary:
      # foot_model_shed_frames), so that a node behind catches up instead of dropping.
      foot_model: true
      foot_model_shed: 0.25
    inputs:
      blobs: {from: [1.blobs, 2.blobs, 3.blobs, 4.blobs, 5.blobs, 6.blobs]}
      images: {from: [1.image, 2.image, 3.image, 4.image, 5.image, 6.image]}
    outputs:
      views: {shape: [6, 6, 6], dtype: float64, async: true}
