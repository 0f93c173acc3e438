# @package model
name: stm
frames: 4
