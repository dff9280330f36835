# yaml-language-server: $schema=../connection.schema.json
# The single-node version of spatial.yaml: box3 on the whole frame (margin 1 pads the
# frame's edge the way rpv.split pads the outer tiles).
cluster: {name: ex-spatial-1, frame_rate: 30, sync: 0, frames: 60, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  2:
    keyword: rpv.apply
    args: {fn: box3, margin: 1}
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  3:
    keyword: rpv.record
    inputs: {in: {from: 2.out}}
