# yaml-language-server: $schema=connection.schema.json
# The paper's motion-capture layout (Fig. 15): one sync PC sends the FSS to six camera PCs
# (capture and 2-D processing, 320x240 YUV422 at 30 fps); one integration PC gathers the six
# cameras' results by frame number, reconstructs 3-D, generates the motion and renders it,
# and sends the predicted 3-D blob positions back to the cameras as async data.
#
# The keywords are the built-in rpv.source / rpv.sink stand-ins, so this file runs without
# the mocap package; the mocap demo uses the same layout with mocap.* keywords.
cluster:
  name: mocap
  frame_rate: 30
  sync: 0
  frames: 0               # until stopped
  error_mode: data_missing
nodes:
  0: {keyword: rpv.sync}
  1: &camera
    keyword: rpv.source
    args: {pattern: counter}
    outputs:
      blobs: {shape: [6, 5], dtype: float32}      # per point: x, y, sxx, sxy, syy (pixels)
    async_inputs:
      predicted: {from: 7.predicted}             # predicted 3-D points, for the next frame
  2: *camera
  3: *camera
  4: *camera
  5: *camera
  6: *camera
  7:
    keyword: rpv.sink
    min_sources: 2          # 3-D needs two views: proceed when at least two cameras arrived
    inputs:
      cams: {from: [1.blobs, 2.blobs, 3.blobs, 4.blobs, 5.blobs, 6.blobs]}
    outputs:
      predicted: {shape: [6, 3], dtype: float32, async: true}   # metres, world frame
