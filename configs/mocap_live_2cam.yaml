# yaml-language-server: $schema=connection.schema.json
# The two-camera motion capture on real cameras (issue 14): no session folder, no studio.
#
#   PC 0  rpv.sync        vertical-sync clock: sends the FSS to the camera PCs
#   PC 1-2 mocap.capture  one camera each: `source:` is where its frames come from -- a
#                         device index (0), an rtsp:// or http:// URL (an MJPEG stream
#                         works), a video file, an image folder or a printf pattern
#                         (cam1/%04d.jpg) -- and `calibration:` the rig's calibration file;
#                         the frame size is the calibration's (portrait too): set the
#                         `image` output to [height, width, 2] of that size
#   PC 7  mocap.integrate 3-D, filter, IK, occlusion prediction; the run folder
#
# The blob detector's models come from a warm-up window read when the node starts
# (`warmup_frames`, default 60: 2 s of a stream): the background with the person excluded,
# and, unless `skin:` (mocap train-color) or skin.toml beside the calibration file gives
# one, the skin model self-trained from those frames; the node's summary reports both with
# their quality figures. `detector: keypoints` uses the learned detector instead. Unknown or
# wrong args are an error naming the PC and the key, when the node starts. Both cameras
# must stay alive (min_sources: 2), else the run fails naming each camera's error.
#
#   rpv-sim configs/mocap_live_2cam.yaml
cluster:
  name: mocap-live2
  frame_rate: 30
  sync: 0
  frames: 0              # until Ctrl-C (a live camera has no end)
  error_mode: data_missing
nodes:
  0: {keyword: rpv.sync}
  1: &camera
    keyword: mocap.capture
    args:
      source: 0                        # the first camera device on this PC
      calibration: calibration.toml    # the rig (cameras in PC order unless camera: N)
      detector: blobs
    outputs:
      # per point: u, v (px), visible, occluded, confidence, area (px)
      blobs: {shape: [6, 6], dtype: float32}
      image: {shape: [240, 320, 2], dtype: uint8}   # YUV422 at the calibrated size
    async_inputs:
      views: {from: 7.views}
  2:
    <<: *camera
    args:
      source: rtsp://192.168.0.12/stream1
      calibration: calibration.toml
      detector: blobs
  7:
    keyword: mocap.integrate
    min_sources: 2
    args:
      calibration: calibration.toml
      out: runs/mocap_live_2cam
      mosaic: true
    inputs:
      blobs: {from: [1.blobs, 2.blobs]}
      images: {from: [1.image, 2.image]}
    outputs:
      views: {shape: [2, 6, 6], dtype: float64, async: true}
