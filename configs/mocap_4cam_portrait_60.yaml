# yaml-language-server: $schema=connection.schema.json
# Four portrait cameras (240x426) at 60 fps (issue 15): the studio's 4-camera rig (90
# degrees apart) with phone-like portrait images, the same dataflow as mocap_6cam.yaml:
#
#   PC 0  rpv.sync        vertical-sync clock: sends the FSS to the camera PCs
#   PC 1-4 mocap.capture  one camera each: 240x426 YUV422 (studio, prerendered), 2-D blobs
#   PC 5  mocap.integrate 3-D, viewpoint selection, filter, IK, prediction back (views)
#
#   rpv-sim configs/mocap_4cam_portrait_60.yaml
cluster:
  name: mocap4-portrait-60
  frame_rate: 60
  sync: 0
  frames: 1200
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
      cameras: 4           # studio rig size
      size: [240, 426]     # portrait cameras: width 240, height 426
      motion: turn         # studio motion: wave, walk, turn, cross, reach
      seed: 0
      studio_fps: 60       # the studio renders the motion at 60 fps (default 30)
      # Render the studio frames before the first FSS, as a camera's capture costs no CPU
      # (live rendering is ~1.3 ms a frame per camera; false renders each frame at its FSS).
      prerender: true
    outputs:
      # per point: u, v (px), visible, occluded, confidence, area (px)
      blobs: {shape: [6, 6], dtype: float32}
      image: {shape: [426, 240, 2], dtype: uint8}   # the YUV422 frame, for the mosaic
    async_inputs:
      # The prediction projected into every camera: (cameras, 6, 6) u, v (px), visible 0/1,
      # du, dv (px a frame) and the frame it is for (the camera ages it to its own frame)
      views: {from: 5.views}
  2: *camera
  3: *camera
  4: *camera
  5:
    keyword: mocap.integrate
    min_sources: 2          # 3-D needs two views: go on with the cameras that arrived
    args:
      <<: *studio
      out: runs/mocap_4cam_portrait_60  # the run folder (also named in the node summary and on stderr)
      mosaic: true
      mosaic_every: 6       # every 6th frame, played at 10 fps
      mosaic_mode: deferred # kept during the run, composed and encoded after it (~9 ms a frame)
      figure: lines         # the fitted figure as lines (capsules cost ~7x more to draw)
      # No foot model at 60 fps (docs/fusion.md): it costs ~1.3-1.7 ms CPU a frame on the
      # 2-core AMD EPYC (family 26), and with other work on the machine (55 % of it) the
      # 6-camera job then dropped 52 % of the frames against 6 % without it (300 frames,
      # paired runs). The 30 fps configs keep it on.
      foot_model: false
    inputs:
      blobs: {from: [1.blobs, 2.blobs, 3.blobs, 4.blobs]}
      images: {from: [1.image, 2.image, 3.image, 4.image]}
    outputs:
      views: {shape: [4, 6, 6], dtype: float64, async: true}
