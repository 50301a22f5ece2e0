# @package _global_
env:
  name: hopper
# dataset: null -> hopper-medium, or the name of the file given as dataset_path
