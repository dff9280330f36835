# incomplete_data with the same fault; fallback: partial. Output is never late: frames 10-14
# leave PC 2 by their deadline marked INCOMPLETE, the sink classifies what they carry.
cluster: {name: burn-id-partial, frame_rate: 30, sync: 0, frames: 40}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    outputs: {out: {shape: [120, 160, 2], dtype: uint8}}
  2:
    keyword: rpv.burn
    error_mode: incomplete_data
    fallback: partial
    args: {ms: 83.3, first: 10, last: 14, mode: sleep, cooperative: true}
    inputs: {in: {from: 1.out}}
    # 4 send buffers: a frame that misses its deadline keeps its buffer until the
    # cancelled burn returns (the worker may still write it), the sink holds up to two
    # (one it reads, one queued), and the fallback needs one more. With 3, a stall that
    # delays the worker's return made the fallback a no_buffer drop (1 run in ~10).
    outputs: {out: {shape: [120, 160, 2], dtype: uint8, buffers: 4}}
  3:
    keyword: rpv.sink
    error_mode: incomplete_data
    inputs: {in: {from: 2.out}}
