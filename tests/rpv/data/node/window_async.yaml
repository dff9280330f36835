# A 3-frame window (i_num = 3) on the sink's input, and async feedback from the sink back to
# the source (the sink sends {"frame": f} each frame; the source records its age).
cluster: {name: window-async, frame_rate: 30, sync: 0, frames: 45}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    # 5 send buffers: the sink's window holds 2 old frames besides the new one.
    outputs: {out: {shape: [64], dtype: uint8, buffers: 5}}
    async_inputs: {fb: {from: 2.fb}}
  2:
    keyword: rpv.sink
    args: {feedback: fb}
    inputs: {in: {from: 1.out, frames: 3, buffers: 5}}
    outputs: {fb: {shape: [1], dtype: int64, async: true}}
