# complete_queuing with the same fault: every frame reaches the sink in order.
cluster: {name: burn-cq, frame_rate: 30, sync: 0, frames: 40, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [120, 160, 2], dtype: uint8, buffers: 12}}
  2:
    keyword: rpv.burn
    args: {ms: 83.3, first: 10, last: 14, mode: sleep}
    inputs: {in: {from: 1.out, buffers: 12}}
    outputs: {out: {shape: [120, 160, 2], dtype: uint8}}
  3:
    keyword: rpv.sink
    inputs: {in: {from: 2.out}}
