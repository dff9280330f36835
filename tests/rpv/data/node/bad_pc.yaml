# A connection file with a reference to a PC that does not exist.
cluster: {frame_rate: 30, sync: 0, frames: 10}
nodes:
  0: {keyword: rpv.sync}
  1:
    keyword: rpv.sink
    inputs: {in: {from: 9.out}}
