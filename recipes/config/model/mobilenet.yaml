# @package model
name: mobilenet  # the other fields: ModelConfig defaults
# one MobileNetV2 for actor and critics (null: the model's default, shared); separate: one per network
trunk: null
