# yaml-language-server: $schema=../connection.schema.json
# The single-node version of temporal.yaml: one worker gets every frame.
cluster: {name: ex-temporal-1, frame_rate: 30, sync: 0, frames: 60, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  2: {keyword: rpv.apply, args: {fn: gradient}, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [96, 128]}}}
  3:
    keyword: rpv.record
    inputs: {in: {from: 2.out}}
