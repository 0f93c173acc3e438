# @package model
name: mobilenet
frames: 4
