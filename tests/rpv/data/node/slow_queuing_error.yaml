# complete_queuing with a permanently slow stage and on_full: error on the source: the run
# stops with a clear DeadlineError instead of counting not_captured frames.
cluster: {name: slow-cq-error, frame_rate: 30, sync: 0, frames: 45, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    on_full: error
    outputs: {out: {shape: [64], dtype: uint8, buffers: 2}}
  2:
    keyword: rpv.burn
    args: {ms: 50, mode: sleep}
    inputs: {in: {from: 1.out, buffers: 2}}
    outputs: {out: {shape: [64], dtype: uint8, buffers: 2}}
  3:
    keyword: rpv.sink
    inputs: {in: {from: 2.out}}
