# yaml-language-server: $schema=../connection.schema.json
# Function parallel: every frame goes (broadcast) to two different tasks, blur and edges,
# on two nodes; rpv.join stacks their results per frame (inputs are matched by frame
# number). The same work on one node: function_single.yaml (args.fns runs both).
cluster: {name: ex-function, frame_rate: 30, sync: 0, frames: 60, error_mode: complete_queuing}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.source
    args: {pattern: noise, seed: 1}
    outputs: {out: {shape: [96, 128], dtype: uint8}}
  2: {keyword: rpv.apply, args: {fn: box3}, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [96, 128]}}}
  3: {keyword: rpv.apply, args: {fn: gradient}, inputs: {in: {from: 1.out}}, outputs: {out: {shape: [96, 128]}}}
  4:
    keyword: rpv.join
    inputs: {blur: {from: 2.out}, edges: {from: 3.out}}
    outputs: {out: {shape: [2, 96, 128], dtype: uint8}}
  5:
    keyword: rpv.record
    inputs: {in: {from: 4.out}}
