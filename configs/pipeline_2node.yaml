# yaml-language-server: $schema=connection.schema.json
# The smallest cluster: a sync PC, one source, one sink (rpv-sim configs/pipeline_2node.yaml).
#
#   0 rpv.sync --FSS--> 1 rpv.source --out--> 2 rpv.sink
#
# All nodes omit `host`, so they run on one machine and frames move through shared memory.
cluster:
  frame_rate: 30          # vertical-sync rate, Hz
  sync: 0                 # PC whose clock emits the frame sync signal (FSS)
  frames: 90              # the paper's frame_num; 0 = until stopped
  error_mode: data_missing
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: counter}
    outputs:
      out: {shape: [240, 320, 2], dtype: uint8}   # one 320x240 YUV422 frame
  2:
    keyword: rpv.sink
    inputs:
      in: {from: 1.out}
