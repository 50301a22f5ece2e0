# @package _global_
env:
  name: walker2d
dataset: walker2d-medium
