# @package _global_
env:
  name: hopper
dataset: hopper-medium
