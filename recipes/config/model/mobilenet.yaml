# @package model
name: mobilenet  # the other fields: ModelConfig defaults (model.trunk: the model's own, one MobileNetV2 shared)
