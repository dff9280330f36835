# complete_queuing with a permanently slow stage (50 ms per frame at 30 fps): backpressure
# reaches the source, which counts frames it could not capture.
cluster: {name: slow-cq, frame_rate: 30, sync: 0, frames: 45, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [64], dtype: uint8, buffers: 2}}
  2:
    keyword: rpv.burn
    args: {ms: 50, mode: sleep}
    inputs: {in: {from: 1.out, buffers: 2}}
    outputs: {out: {shape: [64], dtype: uint8, buffers: 2}}
  3:
    keyword: rpv.sink
    inputs: {in: {from: 2.out}}
