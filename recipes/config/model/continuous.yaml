# @package model
name: continuous
frames: 4
