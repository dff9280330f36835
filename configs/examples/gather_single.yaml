# yaml-language-server: $schema=../connection.schema.json
# The single-node version of gather.yaml: one node produces the three cameras' views.
cluster: {name: ex-gather-1, frame_rate: 30, sync: 0, frames: 60, error_mode: data_missing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: [1, 2, 3]}
    outputs: {out: {shape: [3, 96, 128], dtype: uint8}}
  2:
    keyword: rpv.relay
    inputs: {in: {from: 1.out}}
    outputs: {out: {shape: [3, 96, 128], dtype: uint8}}
  3:
    keyword: rpv.record
    inputs: {in: {from: 2.out}}
