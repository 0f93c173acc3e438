# @package _global_
# The paper's method: TrainConfig's defaults (the VAE trained beside TD3 from the start line of the fixed train
# corridor, Table 3's reward, one-step targets), judged the paper's way: 100 test flights of latest.pt on the train
# corridor and on the rearranged one (7-5-8-9-2-1-6-4-3). The bars are the paper's stm figures (Table 5: 86.4% and
# 22.6 m on the train corridor; about 70% on the rearranged one).
plan:
  recipe: paper
  checkpoint: latest
  corridors: [train, rearranged]
  bars: ["train.eq2 >= 0.864", "train.distance >= 22.6", "rearranged.eq2 >= 0.70"]
  departures: []
