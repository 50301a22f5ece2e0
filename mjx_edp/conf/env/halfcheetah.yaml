# @package _global_
env:
  name: halfcheetah
dataset: halfcheetah-medium
