# @package _global_
# The fastest configuration measured for one run on a 2-core CPU machine (docs/benchmarks.md): compiled losses
# (needs a C++ compiler), two collector workers that encode their own frames, and the test corridors flown two at a
# time. It changes the run's random streams (two envs collect), not what it learns; a recipe's figures are its own
# speed's.
optim:
  compile: true
collector:
  num_workers: 2
  encode: worker
eval:
  final_workers: 2
