# @package model
name: single
frames: 4
